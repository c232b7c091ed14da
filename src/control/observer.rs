//! Which estimator a controller decides on: what it is allowed to know about the belt.

/// Which estimator a closed loop uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObserverKind {
    /// The true binned state, as the simulated line reports it ([`crate::control::Measurement::Truth`]).
    #[default]
    Truth,
    /// Camera detections (or measurement vectors) and the Kalman filter.
    Camera,
}

impl std::str::FromStr for ObserverKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "truth" => Ok(ObserverKind::Truth),
            "camera" => Ok(ObserverKind::Camera),
            _ => Err(format!("`{s}`: expected `truth` or `camera`")),
        }
    }
}

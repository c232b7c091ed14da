//! The formulations shipped in `formulations/`, compiled into the binary.

/// Name of the embedded default formulation.
pub const DEFAULT_FORMULATION: &str = "paper-3mat";

const BUILTIN: &[(&str, &str)] = &[
    ("paper-2mat", include_str!("../../formulations/paper-2mat.toml")),
    ("paper-2mat-metered", include_str!("../../formulations/paper-2mat-metered.toml")),
    ("paper-3mat", include_str!("../../formulations/paper-3mat.toml")),
    ("paper-4mat", include_str!("../../formulations/paper-4mat.toml")),
    ("lab-2mat", include_str!("../../formulations/lab-2mat.toml")),
    ("mrf-line", include_str!("../../formulations/mrf-line.toml")),
];

/// The TOML text of a built-in formulation.
pub fn builtin(name: &str) -> Option<&'static str> {
    let name = name.strip_suffix(".toml").unwrap_or(name);
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Names of the built-in formulations.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

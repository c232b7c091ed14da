//! Infeed given as data: a piecewise schedule of compositions, or a recorded CSV log.

use std::fmt::Write as _;

use super::InfeedSeries;
use crate::csvio::Table;
use crate::error::{Error, Result};
use crate::formulation::MAX_QUANTITY;

/// A piecewise-constant infeed: each segment holds from its start time to the next one.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// Segment start times (s), increasing, the first at 0.
    pub start_s: Vec<f64>,
    /// Per segment, the infeed of each material (per-step units).
    pub values: Vec<Vec<f64>>,
}

impl Schedule {
    /// Samples the schedule at the start of each of `steps` steps of `dt_s` seconds.
    pub fn sample(&self, n: usize, steps: usize, dt_s: f64) -> InfeedSeries {
        sample_hold(&self.start_s, &self.values, n, steps, dt_s)
    }
}

/// Zero-order hold of rows `(t_r, values_r)` at `t_k = k dt`: the last row with `t_r <= t_k`.
fn sample_hold(times: &[f64], rows: &[Vec<f64>], n: usize, steps: usize, dt_s: f64) -> InfeedSeries {
    let mut out = InfeedSeries::zeros(n, steps);
    let mut r = 0;
    for k in 0..steps {
        let t = k as f64 * dt_s;
        while r + 1 < times.len() && times[r + 1] <= t + 1e-9 {
            r += 1;
        }
        out.values[k * n..(k + 1) * n].copy_from_slice(&rows[r]);
    }
    out
}

/// Parses a recorded infeed CSV: header `time_s,<material>,...` (every material of the
/// formulation, any order, names quoted where they hold a comma), then rows of time (s,
/// increasing) and values in physical units; `scale` converts them to per-step units.
/// Sampled by zero-order hold. Read by [`crate::csvio::Table`]: a byte-order mark, quoted
/// fields and `#` comment lines are accepted; errors name the file, line and column.
pub fn read_csv_str(text: &str, origin: &str, materials: &[String], scale: f64, steps: usize, dt_s: f64) -> Result<InfeedSeries> {
    let t = Table::parse(text, origin, "`time_s,<material>,...`")?;
    if t.header.first().map(String::as_str) != Some("time_s") {
        return Err(Error::parse(
            origin,
            format!("header: first column must be `time_s`, found `{}`", t.header.first().map_or("", String::as_str)),
        ));
    }
    let index = materials.iter().map(|m| t.column(m)).collect::<Result<Vec<usize>>>()?;
    t.require_full_rows()?;
    let (mut times, mut rows) = (Vec::with_capacity(t.rows.len()), Vec::with_capacity(t.rows.len()));
    for r in 0..t.rows.len() {
        let num = |c: usize| -> Result<f64> {
            let v = t.number(r, c)?;
            if c > 0 && v < 0.0 {
                return Err(t.error_at(r, c, format!("{v} must be finite and >= 0")));
            }
            if c > 0 && v * scale > MAX_QUANTITY {
                let per_step = crate::formulation::show(v * scale);
                return Err(t.error_at(
                    r,
                    c,
                    format!("{} is {per_step} per step, above the limit {MAX_QUANTITY:e}", crate::formulation::show(v)),
                ));
            }
            if c == 0 && v > crate::formulation::MAX_DURATION_S {
                return Err(t.error_at(
                    r,
                    c,
                    format!(
                        "time {} s is beyond the longest run ({:e} s)",
                        crate::formulation::show(v),
                        crate::formulation::MAX_DURATION_S
                    ),
                ));
            }
            Ok(v)
        };
        let time = num(0)?;
        if times.last().is_some_and(|&p| time <= p) {
            return Err(t.error_at(r, 0, format!("time {time} is not after the previous row")));
        }
        times.push(time);
        rows.push(index.iter().map(|&c| num(c).map(|v| v * scale)).collect::<Result<Vec<f64>>>()?);
    }
    if rows.is_empty() {
        return Err(Error::parse(origin, "no data rows"));
    }
    Ok(sample_hold(&times, &rows, materials.len(), steps, dt_s))
}

/// [`read_csv_str`] on a file.
pub fn read_csv(path: &str, materials: &[String], scale: f64, steps: usize, dt_s: f64) -> Result<InfeedSeries> {
    let text = crate::io::read_text(path)?;
    read_csv_str(&text, path, materials, scale, steps, dt_s)
}

/// Writes a series as CSV (`time_s,<material>,...`, names quoted where CSV needs it),
/// values divided by `scale` to give physical units, so [`read_csv_str`] reads it back.
pub fn write_csv(series: &InfeedSeries, materials: &[String], scale: f64, dt_s: f64) -> String {
    let mut s = crate::csvio::record(std::iter::once("time_s").chain(materials.iter().map(String::as_str)));
    for k in 0..series.steps() {
        let _ = write!(s, "{}", k as f64 * dt_s);
        for v in series.at(k) {
            let _ = write!(s, ",{}", v / scale);
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_and_hold() {
        let mats = vec!["a".to_string(), "b".to_string()];
        let text = "time_s,b,a\n0,1,2\n2.5,3,4\n";
        let s = read_csv_str(text, "t.csv", &mats, 0.5, 5, 1.0).unwrap();
        // Steps at t = 0,1,2 hold row 0; t = 3,4 row 1. Columns reordered to (a, b).
        assert_eq!(s.at(0), &[1.0, 0.5]);
        assert_eq!(s.at(2), &[1.0, 0.5]);
        assert_eq!(s.at(3), &[2.0, 1.5]);
        let back = read_csv_str(&write_csv(&s, &mats, 0.5, 1.0), "w.csv", &mats, 0.5, 5, 1.0).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn csv_errors_name_the_line() {
        let mats = vec!["a".to_string()];
        let e = read_csv_str("time_s,a\n0,1\n1,x\n", "t.csv", &mats, 1.0, 3, 1.0).unwrap_err();
        assert!(e.to_string().contains("line 3"), "{e}");
        let e = read_csv_str("time_s,a\n0,1\n0,2\n", "t.csv", &mats, 1.0, 3, 1.0).unwrap_err();
        assert!(e.to_string().contains("not after"), "{e}");
        let e = read_csv_str("time_s,b\n0,1\n", "t.csv", &mats, 1.0, 3, 1.0).unwrap_err();
        assert!(e.to_string().contains("no column `a`"), "{e}");
        let e = read_csv_str("time_s,a\n0,NaN\n", "t.csv", &mats, 1.0, 3, 1.0).unwrap_err();
        assert!(e.to_string().contains("finite"), "{e}");
        let e = read_csv_str("time_s,a\n0,-1\n", "t.csv", &mats, 1.0, 3, 1.0).unwrap_err();
        assert_eq!(e.to_string(), "t.csv: line 2, column `a`: -1 must be finite and >= 0");
    }
}

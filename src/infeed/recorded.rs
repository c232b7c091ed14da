//! Infeed given as data: a piecewise schedule of compositions, or a recorded CSV log.

use super::InfeedSeries;
use crate::error::{Error, Result};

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
/// formulation, any order), then rows of time (s, increasing) and values in physical
/// units; `scale` converts them to per-step units. Sampled by zero-order hold.
pub fn read_csv_str(text: &str, origin: &str, materials: &[String], scale: f64, steps: usize, dt_s: f64) -> Result<InfeedSeries> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (_, header) = lines.next().ok_or_else(|| Error::parse(origin, "empty file: expected a header `time_s,<material>,...`"))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.first() != Some(&"time_s") {
        return Err(Error::parse(origin, format!("line 1: first column must be `time_s`, found `{}`", cols.first().unwrap_or(&""))));
    }
    let mut index = Vec::with_capacity(materials.len());
    for m in materials {
        let c = cols.iter().position(|c| c == m).ok_or_else(|| Error::parse(origin, format!("line 1: no column for material `{m}`")))?;
        index.push(c);
    }
    let (mut times, mut rows) = (Vec::new(), Vec::new());
    for (ln, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != cols.len() {
            return Err(Error::parse(origin, format!("line {}: {} cells, the header has {}", ln + 1, cells.len(), cols.len())));
        }
        let num = |c: usize| -> Result<f64> {
            let v: f64 = cells[c]
                .parse()
                .map_err(|_| Error::parse(origin, format!("line {}: `{}` in column `{}` is not a number", ln + 1, cells[c], cols[c])))?;
            if !v.is_finite() || (c > 0 && v < 0.0) {
                return Err(Error::parse(origin, format!("line {}: {v} in column `{}` must be finite and >= 0", ln + 1, cols[c])));
            }
            Ok(v)
        };
        let t = num(0)?;
        if times.last().is_some_and(|&p| t <= p) {
            return Err(Error::parse(origin, format!("line {}: time {t} is not after the previous row", ln + 1)));
        }
        times.push(t);
        rows.push(index.iter().map(|&c| num(c).map(|v| v * scale)).collect::<Result<Vec<f64>>>()?);
    }
    if rows.is_empty() {
        return Err(Error::parse(origin, "no data rows"));
    }
    Ok(sample_hold(&times, &rows, materials.len(), steps, dt_s))
}

/// [`read_csv_str`] on a file.
pub fn read_csv(path: &str, materials: &[String], scale: f64, steps: usize, dt_s: f64) -> Result<InfeedSeries> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    read_csv_str(&text, path, materials, scale, steps, dt_s)
}

/// Writes a series as CSV (`time_s,<material>,...`), values divided by `scale` to give
/// physical units, so [`read_csv_str`] reads it back.
pub fn write_csv(series: &InfeedSeries, materials: &[String], scale: f64, dt_s: f64) -> String {
    let mut s = String::from("time_s");
    for m in materials {
        s.push(',');
        s.push_str(m);
    }
    s.push('\n');
    for k in 0..series.steps() {
        s.push_str(&format!("{}", k as f64 * dt_s));
        for v in series.at(k) {
            s.push_str(&format!(",{}", v / scale));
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
        assert!(e.to_string().contains("material `a`"), "{e}");
        let e = read_csv_str("time_s,a\n0,NaN\n", "t.csv", &mats, 1.0, 3, 1.0).unwrap_err();
        assert!(e.to_string().contains("finite"), "{e}");
    }
}

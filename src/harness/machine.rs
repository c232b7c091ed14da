//! Where and with what a benchmark ran: date, CPU model and cores, rustc, crate versions,
//! git commit. Recorded in `meta.json` when a run starts, printed in the report header.

use serde::{Deserialize, Serialize};

/// The machine and build of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// UTC date and time the run started (`2026-12-13T01:40:00Z`).
    pub date: String,
    /// Host name (from `/etc/hostname`), or `unknown`.
    pub host: String,
    /// CPU model (from `/proc/cpuinfo`), or `unknown`.
    pub cpu: String,
    /// Logical cores available to the process.
    pub cores: usize,
    /// `rustc --version` of the toolchain on the path, or `unknown`.
    pub rustc: String,
    /// Version of `lcv`.
    pub lcv: String,
    /// Versions of the main dependencies, from the `Cargo.lock` the binary was built with.
    pub crates: Vec<(String, String)>,
    /// `git rev-parse HEAD` in the working directory (with `-dirty` when there are
    /// uncommitted changes), or `unknown`.
    pub git_commit: String,
}

const LOCK: &str = include_str!("../../Cargo.lock");
const KEY_CRATES: &[&str] = &["clarabel", "faer", "nalgebra", "serde", "toml", "clap", "rayon", "plotters", "rand_chacha"];

fn command_line(cmd: &str, args: &[&str]) -> Option<String> {
    let out = std::process::Command::new(cmd).args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string()).filter(|s| !s.is_empty())
}

/// Versions of `names` in a `Cargo.lock` text (first match of each).
pub fn lock_versions(lock: &str, names: &[&str]) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for name in names {
        let tag = format!("name = \"{name}\"\nversion = \"");
        if let Some(p) = lock.find(&tag) {
            let rest = &lock[p + tag.len()..];
            if let Some(end) = rest.find('"') {
                out.push((name.to_string(), rest[..end].to_string()));
            }
        }
    }
    out
}

/// `YYYY-MM-DDTHH:MM:SSZ` of a Unix time (s), proleptic Gregorian calendar.
pub fn iso_utc(unix_s: u64) -> String {
    let (days, secs) = ((unix_s / 86_400) as i64, unix_s % 86_400);
    // Days to civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", secs / 3600, secs / 60 % 60, secs % 60)
}

/// The current UTC time as [`iso_utc`].
pub fn now_utc() -> String {
    iso_utc(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0))
}

impl Machine {
    /// Describes this machine and build now.
    pub fn detect() -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string()))
            .unwrap_or_else(|| "unknown".into());
        let host = std::fs::read_to_string("/etc/hostname").map(|s| s.trim().to_string()).unwrap_or_else(|_| "unknown".into());
        let git = command_line("git", &["rev-parse", "HEAD"]).map(|c| {
            let dirty = command_line("git", &["status", "--porcelain", "--untracked-files=no"]).is_some();
            if dirty {
                c + "-dirty"
            } else {
                c
            }
        });
        Machine {
            date: now_utc(),
            host,
            cpu,
            cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            rustc: command_line("rustc", &["--version"]).unwrap_or_else(|| "unknown".into()),
            lcv: env!("CARGO_PKG_VERSION").into(),
            crates: lock_versions(LOCK, KEY_CRATES),
            git_commit: git.unwrap_or_else(|| "unknown".into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_by_hand() {
        assert_eq!(iso_utc(0), "1970-01-01T00:00:00Z");
        // 2000-02-29 12:34:56 UTC = 951827696 (leap day of a century leap year).
        assert_eq!(iso_utc(951_827_696), "2000-02-29T12:34:56Z");
        assert_eq!(iso_utc(1_704_067_199), "2023-12-31T23:59:59Z");
    }

    #[test]
    fn lock_versions_found() {
        let lock = "[[package]]\nname = \"serde\"\nversion = \"1.0.1\"\n";
        assert_eq!(lock_versions(lock, &["serde", "faer"]), vec![("serde".to_string(), "1.0.1".to_string())]);
        assert!(lock_versions(LOCK, &["serde"]).len() == 1);
    }
}

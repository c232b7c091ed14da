//! Pieces shared by several subcommands.

use crate::error::Result;
use crate::formulation::{Formulation, DEFAULT_FORMULATION};

/// Loads `--formulation` (a path or a built-in name), or the embedded default.
pub fn load_formulation(arg: &Option<String>) -> Result<Formulation> {
    Formulation::load(arg.as_deref().unwrap_or(DEFAULT_FORMULATION))
}

/// Number of steps in `hours` of simulated time, bounded by [`crate::formulation::MAX_STEPS`]
/// ([`crate::stats::steps_for_hours`] for the option `--hours`).
pub fn steps_for_hours(f: &Formulation, hours: f64) -> Result<usize> {
    crate::stats::steps_for_hours(f.belt.step_s, hours, "--hours")
}

/// Checks output file `out` of flag `field` before any work (exit 2 naming the flag): `-`
/// passes; otherwise it must be writable as a regular file and be none of `inputs` (flag,
/// path if given), compared canonicalised, so an output never destroys an input. An
/// output that does not exist yet is fine.
pub fn check_output(field: &str, out: &str, inputs: &[(&str, Option<&str>)]) -> Result<()> {
    let given: Vec<(&str, &str)> = inputs.iter().filter_map(|(f, p)| p.map(|p| (*f, p))).collect();
    crate::io::check_output_file(field, out, &given)
}

/// Checks output directory `dir` of flag `field` before any work: neither it nor any of
/// its parents may be a file (the directory is created, and files written into it).
pub fn check_out_dir(field: &str, dir: &str) -> Result<()> {
    match std::path::Path::new(dir).ancestors().find(|p| !p.as_os_str().is_empty() && p.exists() && !p.is_dir()) {
        Some(file) => Err(crate::error::Error::invalid(field, format!("{dir}: {} is a file, not a directory", file.display()))),
        None => Ok(()),
    }
}

/// The recorded infeed CSV formulation `f` reads (`infeed.csv`, resolved against the
/// formulation file), if its infeed source is `csv`: an input an output must not overwrite.
pub fn infeed_csv_input(f: &Formulation) -> Option<String> {
    if f.infeed.source != crate::formulation::InfeedSource::Csv {
        return None;
    }
    let rel = f.infeed.csv.as_deref()?;
    Some(match &f.base_dir {
        Some(d) if std::path::Path::new(rel).is_relative() => d.join(rel).to_string_lossy().into_owned(),
        _ => rel.to_string(),
    })
}

/// Writes `text` to `path` atomically, or to stdout for `-`.
pub fn write_out(path: &str, text: &str) -> Result<()> {
    if path == "-" {
        print!("{text}");
        Ok(())
    } else {
        crate::io::write_atomic(path, text.as_bytes())
    }
}

/// Serialises to pretty JSON (infallible for the toolkit's own types).
pub fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).expect("serialisable") + "\n"
}

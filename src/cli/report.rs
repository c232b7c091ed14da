//! `lcv report DIR`: regenerate the Markdown report, LaTeX tables and SVG figures of a
//! results directory.

use std::path::PathBuf;

use crate::error::{Error, Result};

/// Arguments of `lcv report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Results directory written by `lcv bench` (or `lcv bench merge`).
    pub dir: PathBuf,
}

/// Writes the report files and lists them.
pub fn run(a: Args) -> Result<()> {
    if !a.dir.is_dir() {
        let why = if a.dir.exists() { "is not a directory" } else { "does not exist" };
        return Err(Error::invalid("DIR", format!("{} {why}: give a results directory of `lcv bench`", a.dir.display())));
    }
    for p in crate::report::write_report(&a.dir)? {
        println!("{}", p.display());
    }
    Ok(())
}

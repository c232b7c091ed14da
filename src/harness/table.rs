//! Long-format results tables: one row per measurement under a fixed header.
//!
//! The CSV is the record. Each new row is appended with a single `write` of the whole line
//! and flushed, so an interrupted run loses at most the row being written; on resume a
//! last line cut short is detected, dropped and redone, and every complete row is skipped.
//! Whenever a table is opened or finished it is rewritten whole, atomically (temporary
//! file + rename), sorted by the integer `job` column (the first), so a resumed, sharded
//! or merged run ends with byte-identical files. The JSON beside it (an array of objects,
//! numbers as numbers) is rewritten atomically from the same rows every
//! [`JSON_EVERY`] rows and at the end. (Rewriting the whole file after every row would
//! make a long suite quadratic in its number of rows.)

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::write_atomic;

/// Type of a column, for the JSON form and for parsing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Integer (`u64`).
    Int,
    /// Floating point; empty means missing (`null` in JSON).
    Float,
    /// Text.
    Text,
}

/// Columns of a table: name and kind; the first is the integer `job`.
pub type Columns = &'static [(&'static str, Kind)];

/// Rows appended between two rewrites of the JSON file.
pub const JSON_EVERY: usize = 64;

/// A results table held in memory and mirrored to `<stem>.csv` and `<stem>.json`.
#[derive(Clone, Debug)]
pub struct Table {
    columns: Columns,
    rows: BTreeMap<u64, Vec<String>>,
    csv: Option<PathBuf>,
    json: Option<PathBuf>,
    since_json: usize,
}

/// Quotes a CSV cell when it holds a comma, a quote or a line break.
pub fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Splits CSV text into records of cells (RFC 4180 quoting). The second value says whether
/// the text ended inside an unfinished record (no final line break, or an open quote).
pub fn parse_csv(text: &str) -> (Vec<Vec<String>>, bool) {
    let mut records = Vec::new();
    let (mut rec, mut cell) = (Vec::new(), String::new());
    let (mut quoted, mut chars) = (false, text.chars().peekable());
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                cell.push('"');
            }
            (true, '"') => quoted = false,
            (true, c) => cell.push(c),
            (false, '"') if cell.is_empty() => quoted = true,
            (false, ',') => rec.push(std::mem::take(&mut cell)),
            (false, '\r') => {}
            (false, '\n') => {
                rec.push(std::mem::take(&mut cell));
                records.push(std::mem::take(&mut rec));
            }
            (false, c) => cell.push(c),
        }
    }
    let partial = quoted || !cell.is_empty() || !rec.is_empty();
    (records, partial)
}

impl Table {
    /// An empty table not tied to files.
    pub fn new(columns: Columns) -> Self {
        assert_eq!(columns.first().map(|c| c.0), Some("job"), "the first column is `job`");
        Table { columns, rows: BTreeMap::new(), csv: None, json: None, since_json: 0 }
    }

    /// The table of `dir/<stem>.csv`, loaded if it exists (resume), then written back whole
    /// (so appends start on a clean line). A last record cut short by a kill is dropped
    /// with a warning on stderr; any other malformed record is an error naming the file
    /// and line.
    pub fn open(dir: &Path, stem: &str, columns: Columns) -> Result<Self> {
        let mut t = Self::new(columns);
        let csv = dir.join(format!("{stem}.csv"));
        if csv.exists() {
            let text = crate::io::read_text(&csv)?;
            t.load_csv(&text, &csv.display().to_string())?;
        }
        t.csv = Some(csv);
        t.json = Some(dir.join(format!("{stem}.json")));
        t.save()?;
        Ok(t)
    }

    /// Adds the rows of CSV `text` (with header); `origin` names it in errors.
    pub fn load_csv(&mut self, text: &str, origin: &str) -> Result<()> {
        let (mut records, partial) = parse_csv(text);
        if partial {
            eprintln!("warning: {origin}: the last row was cut short (interrupted run?); it is dropped and redone");
        }
        if records.is_empty() {
            return Ok(());
        }
        let header = records.remove(0);
        let want: Vec<&str> = self.columns.iter().map(|c| c.0).collect();
        // A table written before trailing float columns were added loads with them empty.
        let missing = &self.columns[header.len().min(want.len())..];
        let older = header.len() < want.len() && header == want[..header.len()] && missing.iter().all(|c| c.1 == Kind::Float);
        if header != want && !older {
            return Err(Error::parse(origin, format!("line 1: header {header:?} is not the expected {want:?}")));
        }
        for (k, mut rec) in records.into_iter().enumerate() {
            let line = k + 2;
            if older && rec.len() == header.len() {
                rec.resize(want.len(), String::new());
            }
            if rec.len() != want.len() {
                return Err(Error::parse(origin, format!("line {line}: {} cells, expected {}", rec.len(), want.len())));
            }
            for ((name, kind), cell) in self.columns.iter().zip(&rec) {
                let ok = match kind {
                    Kind::Int => cell.parse::<u64>().is_ok(),
                    Kind::Float => cell.is_empty() || cell.parse::<f64>().is_ok(),
                    Kind::Text => true,
                };
                if !ok {
                    return Err(Error::parse(origin, format!("line {line}: column `{name}`: `{cell}` is not a {kind:?}")));
                }
            }
            let job: u64 = rec[0].parse().expect("checked");
            self.rows.insert(job, rec);
        }
        Ok(())
    }

    /// Whether the row of `job` is present.
    pub fn has(&self, job: u64) -> bool {
        self.rows.contains_key(&job)
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Inserts a row (cells in column order, `job` first) without writing. A row that
    /// lacks only trailing float columns (written before they were added) gets them empty.
    pub fn insert(&mut self, mut cells: Vec<String>) -> Result<()> {
        if cells.len() < self.columns.len() && self.columns[cells.len()..].iter().all(|c| c.1 == Kind::Float) {
            cells.resize(self.columns.len(), String::new());
        }
        if cells.len() != self.columns.len() {
            return Err(Error::Failed(format!("row of {} cells for {} columns", cells.len(), self.columns.len())));
        }
        let job = cells[0].parse::<u64>().map_err(|_| Error::Failed(format!("job `{}` is not an integer", cells[0])))?;
        self.rows.insert(job, cells);
        Ok(())
    }

    /// Inserts a row and appends it to the CSV in one write (see the module documentation);
    /// rewrites the JSON every [`JSON_EVERY`] rows.
    pub fn push(&mut self, cells: Vec<String>) -> Result<()> {
        use std::io::Write;
        let line = crate::csvio::record(&cells);
        self.insert(cells)?;
        if let Some(p) = &self.csv {
            let shown = p.display().to_string();
            let mut f = std::fs::OpenOptions::new().append(true).create(true).open(p).map_err(|e| Error::io(&shown, e))?;
            f.write_all(line.as_bytes()).and_then(|_| f.flush()).map_err(|e| Error::io(&shown, e))?;
        }
        self.since_json += 1;
        if self.since_json >= JSON_EVERY {
            self.save_json()?;
        }
        Ok(())
    }

    fn save_json(&mut self) -> Result<()> {
        self.since_json = 0;
        match &self.json {
            Some(p) => write_atomic(p, self.to_json().as_bytes()),
            None => Ok(()),
        }
    }

    /// Writes `<stem>.csv` then `<stem>.json`, each by temporary file and rename.
    pub fn save(&self) -> Result<()> {
        if let Some(p) = &self.csv {
            write_atomic(p, self.to_csv().as_bytes())?;
        }
        if let Some(p) = &self.json {
            write_atomic(p, self.to_json().as_bytes())?;
        }
        Ok(())
    }

    /// Sets where [`Self::save`] writes.
    pub fn set_files(&mut self, dir: &Path, stem: &str) {
        self.csv = Some(dir.join(format!("{stem}.csv")));
        self.json = Some(dir.join(format!("{stem}.json")));
    }

    /// The rows in job order.
    pub fn rows(&self) -> impl Iterator<Item = &Vec<String>> {
        self.rows.values()
    }

    /// Index of column `name`.
    pub fn col(&self, name: &str) -> Result<usize> {
        self.columns.iter().position(|c| c.0 == name).ok_or_else(|| Error::Failed(format!("no column `{name}`")))
    }

    /// The CSV text (header, then rows in job order).
    pub fn to_csv(&self) -> String {
        let mut s = crate::csvio::record(self.columns.iter().map(|c| c.0));
        for r in self.rows.values() {
            s.push_str(&crate::csvio::record(r));
        }
        s
    }

    /// The JSON text: an array of objects, one per row, numbers as numbers, missing as null.
    pub fn to_json(&self) -> String {
        let rows: Vec<serde_json::Value> = self
            .rows
            .values()
            .map(|r| {
                let obj = self
                    .columns
                    .iter()
                    .zip(r)
                    .map(|((name, kind), cell)| {
                        let v = match kind {
                            Kind::Int => cell.parse::<u64>().map(serde_json::Value::from).unwrap_or(serde_json::Value::Null),
                            Kind::Float => cell
                                .parse::<f64>()
                                .ok()
                                .and_then(serde_json::Number::from_f64)
                                .map(serde_json::Value::Number)
                                .unwrap_or(serde_json::Value::Null),
                            Kind::Text => serde_json::Value::String(cell.clone()),
                        };
                        (name.to_string(), v)
                    })
                    .collect();
                serde_json::Value::Object(obj)
            })
            .collect();
        serde_json::to_string_pretty(&rows).expect("serialisable") + "\n"
    }
}

/// A float cell: shortest round-trip decimal, empty for `None` or non-finite.
pub fn float_cell(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:?}"),
        _ => String::new(),
    }
}

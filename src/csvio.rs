//! CSV files read and written with the `csv` crate, for every table the toolkit reads
//! (recorded infeeds, speed profiles, controls, frame-time maps) and the ones it writes
//! with user strings in them (material and station names).
//!
//! Reading: [`Table::parse`] takes the whole text; a UTF-8 byte-order mark at the start is
//! dropped, fields may be quoted (`"PET, clear"`), cells are trimmed, lines starting with
//! `#` and blank lines are skipped, the first record is the header. Errors name the file,
//! the line and the column: `infeed.csv: line 4, column `pet`: `x` is not a number`.
//!
//! Writing: [`record`] gives one CSV line, quoting a field only where CSV needs it (a comma,
//! a quote, a line break), so a table without such characters has the same bytes as one
//! joined with commas.

use crate::error::{Error, Result};

/// A parsed CSV table: its header and its data rows, each with its line in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// The file (or other origin) named in errors.
    pub origin: String,
    /// Column names, trimmed.
    pub header: Vec<String>,
    /// Data rows: `(line, cells)`, the line 1-based in the file, cells trimmed.
    pub rows: Vec<(u64, Vec<String>)>,
}

impl Table {
    /// Parses `text` (from `origin`); `expected` describes the header in the error for an
    /// empty file (e.g. "`time_s,<material>,...`").
    pub fn parse(text: &str, origin: &str, expected: &str) -> Result<Table> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut rd = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut header: Option<Vec<String>> = None;
        let mut rows = Vec::new();
        let mut rec = csv::StringRecord::new();
        let bytes = text.as_bytes();
        let (mut line, mut seen) = (1u64, 0usize);
        loop {
            match rd.read_record(&mut rec) {
                Ok(false) => break,
                Ok(true) => {
                    if rec.iter().all(str::is_empty) {
                        continue;
                    }
                    let at = record_start(bytes, rec.position().map_or(0, |p| p.byte() as usize));
                    line += bytes[seen..at].iter().filter(|&&b| b == b'\n').count() as u64;
                    seen = at;
                    let cells: Vec<String> = rec.iter().map(str::to_string).collect();
                    if header.is_none() {
                        header = Some(cells);
                    } else {
                        rows.push((line, cells));
                    }
                }
                Err(e) => {
                    let at = record_start(bytes, e.position().map_or(seen, |p| p.byte() as usize)).max(seen);
                    let line = line + bytes[seen..at].iter().filter(|&&b| b == b'\n').count() as u64;
                    let line = format!("line {line}: ");
                    return Err(Error::parse(origin, format!("{line}not valid CSV: {e}")));
                }
            }
        }
        let header = header.ok_or_else(|| Error::parse(origin, format!("empty file: expected a header {expected}")))?;
        for (c, name) in header.iter().enumerate() {
            if header[..c].contains(name) {
                return Err(Error::parse(origin, format!("header: column `{name}` appears twice")));
            }
        }
        Ok(Table { origin: origin.to_string(), header, rows })
    }

    /// The index of column `name`, or an error naming it and the header found.
    pub fn column(&self, name: &str) -> Result<usize> {
        self.header
            .iter()
            .position(|c| c == name)
            .ok_or_else(|| Error::parse(&self.origin, format!("header: no column `{name}` (found `{}`)", self.header.join(","))))
    }

    /// The cell of data row `r` in column `c` (`""` past the end of a short row).
    pub fn cell(&self, r: usize, c: usize) -> &str {
        self.rows[r].1.get(c).map_or("", String::as_str)
    }

    /// An error at data row `r`, column `c`: `line L, column `name`: what`.
    pub fn error_at(&self, r: usize, c: usize, what: impl std::fmt::Display) -> Error {
        let name = self.header.get(c).map_or("?", String::as_str);
        Error::parse(&self.origin, format!("line {}, column `{name}`: {what}", self.rows[r].0))
    }

    /// An error at data row `r` (no column).
    pub fn row_error(&self, r: usize, what: impl std::fmt::Display) -> Error {
        Error::parse(&self.origin, format!("line {}: {what}", self.rows[r].0))
    }

    /// Checks that every data row has as many cells as the header.
    pub fn require_full_rows(&self) -> Result<()> {
        for (r, (_, cells)) in self.rows.iter().enumerate() {
            if cells.len() != self.header.len() {
                return Err(self.row_error(r, format!("{} cells, the header has {}", cells.len(), self.header.len())));
            }
        }
        Ok(())
    }

    /// The finite number in data row `r`, column `c`, or an error naming line and column.
    pub fn number(&self, r: usize, c: usize) -> Result<f64> {
        let s = self.cell(r, c);
        let v: f64 = s.parse().map_err(|_| self.error_at(r, c, format!("`{s}` is not a number")))?;
        if !v.is_finite() {
            return Err(self.error_at(r, c, format!("{v} is not finite")));
        }
        Ok(v)
    }
}

/// The finite numbers of column `column` of the CSV `text` (from `origin`), one per data
/// row; `expected` describes the header for the error on an empty file.
pub fn read_column(text: &str, origin: &str, column: &str, expected: &str) -> Result<Vec<f64>> {
    let t = Table::parse(text, origin, expected)?;
    let c = t.column(column)?;
    (0..t.rows.len()).map(|r| t.number(r, c)).collect()
}

/// The byte where the record the csv crate reports at `from` begins: its position is where
/// it started reading, before the blank and comment lines it skips.
fn record_start(bytes: &[u8], from: usize) -> usize {
    let mut at = from.min(bytes.len());
    loop {
        let rest = &bytes[at..];
        if rest.starts_with(b"\r\n") {
            at += 2;
        } else if rest.starts_with(b"\n") || rest.starts_with(b"\r") {
            at += 1;
        } else if rest.starts_with(b"#") {
            at += rest.iter().position(|&b| b == b'\n').map_or(rest.len(), |p| p + 1);
        } else {
            return at;
        }
    }
}

/// One CSV line (with its `\n`) of `fields`, each quoted only where CSV needs it (a
/// comma, a quote or a line break; a first field starting with `#`, read as a comment
/// otherwise). Cells are trimmed on reading, so leading or trailing spaces do not survive.
pub fn record<I, S>(fields: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let mut w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
    let mut fields = fields.into_iter();
    let mut line = String::new();
    let first = fields.next();
    let first = first.as_ref().map(AsRef::as_ref);
    let rest: Vec<S> = fields.collect();
    let rest = rest.iter().map(|f| f.as_ref().as_bytes());
    // Writing to a Vec cannot fail.
    match first {
        Some(f) if f.starts_with('#') => {
            line = format!("\"{}\"", f.replace('"', "\"\""));
            if rest.len() > 0 {
                line.push(',');
            }
            let _ = w.write_record(rest);
        }
        Some(f) => {
            let _ = w.write_record(std::iter::once(f.as_bytes()).chain(rest));
        }
        None => {
            let _ = w.write_record(std::iter::empty::<&[u8]>());
        }
    }
    let bytes = w.into_inner().unwrap_or_default();
    line.push_str(&String::from_utf8_lossy(&bytes));
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bom_quotes_comments_and_blank_lines() {
        let t = Table::parse("\u{feff}time_s,\"PET, clear\", hdpe \n# note\n\n0,\"1.5\",2\n", "a.csv", "").unwrap();
        assert_eq!(t.header, vec!["time_s", "PET, clear", "hdpe"]);
        assert_eq!(t.rows, vec![(4, vec!["0".to_string(), "1.5".to_string(), "2".to_string()])]);
        assert_eq!(t.number(0, 1).unwrap(), 1.5);
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let t = Table::parse("a,b\n1,2\n3,x\n", "f.csv", "").unwrap();
        assert_eq!(t.number(1, 1).unwrap_err().to_string(), "f.csv: line 3, column `b`: `x` is not a number");
        // Lines counted across comments, blank lines and a quoted line break.
        let t = Table::parse("a,b\n# c\n\n\"x\ny\",2\n\n# d\n5,z\n", "f.csv", "").unwrap();
        assert_eq!(t.rows.iter().map(|r| r.0).collect::<Vec<_>>(), vec![4, 8]);
        assert_eq!(t.number(1, 1).unwrap_err().to_string(), "f.csv: line 8, column `b`: `z` is not a number");
        assert_eq!(t.column("c").unwrap_err().to_string(), "f.csv: header: no column `c` (found `a,b`)");
        let e = Table::parse("a,a\n", "f.csv", "").unwrap_err();
        assert!(e.to_string().contains("`a` appears twice"), "{e}");
        let e = Table::parse("", "f.csv", "`a`").unwrap_err();
        assert!(e.to_string().contains("empty file"), "{e}");
    }

    #[test]
    fn record_quotes_only_where_needed() {
        assert_eq!(record(["time_s", "pet", "1.5"]), "time_s,pet,1.5\n");
        assert_eq!(record(["time_s", "PET, clear", "say \"hi\""]), "time_s,\"PET, clear\",\"say \"\"hi\"\"\"\n");
        assert_eq!(record(["#a", "b"]), "\"#a\",b\n");
        let t = Table::parse(&(record(["#x", "PET, clear", "q\""]) + "1,2,3\n"), "r.csv", "").unwrap();
        assert_eq!(t.header, vec!["#x", "PET, clear", "q\""]);
    }
}

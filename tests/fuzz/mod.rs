//! A small, deterministic mutation fuzzer for the text parsers: valid documents are
//! mutated (numbers replaced by hostile values, spans deleted or repeated, tokens
//! inserted, bytes flipped, lines swapped, truncation) and every mutant goes through a
//! check that must neither panic nor accept nonsense.
//!
//! A seed fixes every mutant: the same seed and case count give the same inputs. No
//! fuzzing crate is used because the inputs must be valid documents mutated at the level
//! of their tokens (a byte-level engine almost never gets past the TOML or JSON parser),
//! and the whole engine is a few dozen lines.

#![allow(dead_code)]

use std::panic::{catch_unwind, AssertUnwindSafe};

use lcv::rng::Stream;

/// Largest mutant (bytes): repetition is capped so a case stays cheap.
pub const MAX_LEN: usize = 1 << 20;

/// Numbers a hostile or careless writer puts in a field.
const HOSTILE_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-1",
    "1e300",
    "-1e300",
    "1e308",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "Infinity",
    "1e9",
    "1000000000",
    "4294967296",
    "18446744073709551616",
    "9007199254740993",
    "0.5",
    "2.0",
    "-2",
    "7.5",
    "1e15",
    "99",
    "0x10",
    "1_000",
    "\"1\"",
    "true",
    "[]",
    "{}",
    "null",
    "",
];

/// Tokens that break structure.
const TOKENS: &[&str] = &[
    "[", "]", "{", "}", ",", "=", ":", "\"", "'", "\n", "\r\n", "#", "[[", "]]", "\u{feff}", "\u{0}", "é", "\\", "..", "-", "[mpc]",
    "[belt]", "x = 1\n", "\"\":1", ",,", "\t",
];

/// Count and outcome of one parser's run.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// Mutants tried.
    pub cases: usize,
    /// Mutants the parser accepted (and that passed the acceptance check).
    pub accepted: usize,
    /// Mutants rejected with a clear error (exit status 2).
    pub rejected: usize,
}

/// Byte positions of the numbers in `s` (runs of digits, signs, dots and exponents that
/// start with a digit or a sign before a digit).
fn number_spans(s: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        let starts = s[i].is_ascii_digit() || (s[i] == b'-' && s.get(i + 1).is_some_and(u8::is_ascii_digit));
        if starts && (i == 0 || !s[i - 1].is_ascii_alphanumeric() && s[i - 1] != b'_') {
            let a = i;
            i += 1;
            while i < s.len() && (s[i].is_ascii_digit() || matches!(s[i], b'.' | b'e' | b'E' | b'+' | b'-' | b'_')) {
                i += 1;
            }
            out.push((a, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Line spans `[start, end)` of `s`, newline included.
fn line_spans(s: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut a = 0;
    for (i, &b) in s.iter().enumerate() {
        if b == b'\n' {
            out.push((a, i + 1));
            a = i + 1;
        }
    }
    if a < s.len() {
        out.push((a, s.len()));
    }
    out
}

/// One mutation of `doc`, chosen by `rng`.
fn mutate_once(doc: &mut Vec<u8>, rng: &mut Stream) {
    let n = doc.len();
    let pos = |rng: &mut Stream| if n == 0 { 0 } else { rng.below(n + 1) };
    match rng.below(9) {
        // Replace a number (the most productive: ranges and sizes).
        0..=2 => {
            let spans = number_spans(doc);
            if let Some(&(a, b)) = spans.get(if spans.is_empty() { 0 } else { rng.below(spans.len()) }) {
                let v = HOSTILE_NUMBERS[rng.below(HOSTILE_NUMBERS.len())];
                doc.splice(a..b, v.bytes());
            }
        }
        3 => {
            let (a, b) = (pos(rng), pos(rng));
            let (a, b) = (a.min(b), a.max(b).min(a.min(b) + 64));
            doc.drain(a..b);
        }
        4 => {
            let t = TOKENS[rng.below(TOKENS.len())];
            let p = pos(rng);
            doc.splice(p..p, t.bytes());
        }
        5 => {
            let lines = line_spans(doc);
            if !lines.is_empty() {
                let (a, b) = lines[rng.below(lines.len())];
                let times = [1, 2, 10, 1000][rng.below(4)];
                let line = doc[a..b].to_vec();
                for _ in 0..times {
                    if doc.len() + line.len() > MAX_LEN {
                        break;
                    }
                    doc.splice(b..b, line.iter().copied());
                }
            }
        }
        6 => {
            let lines = line_spans(doc);
            if lines.len() >= 2 {
                let (i, j) = (rng.below(lines.len()), rng.below(lines.len()));
                let (i, j) = (i.min(j), i.max(j));
                if i != j {
                    let (a, b) = lines[i];
                    let (c, d) = lines[j];
                    let mut out = doc[..a].to_vec();
                    out.extend_from_slice(&doc[c..d]);
                    out.extend_from_slice(&doc[b..c]);
                    out.extend_from_slice(&doc[a..b]);
                    out.extend_from_slice(&doc[d..]);
                    *doc = out;
                }
            }
        }
        7 => {
            if n > 0 {
                let p = rng.below(n);
                doc[p] = rng.below(256) as u8;
            }
        }
        _ => {
            let p = pos(rng);
            doc.truncate(p);
        }
    }
}

/// The `case`-th mutant of `doc` under `seed`: one to four mutations.
pub fn mutant(doc: &str, seed: u64, label: &str, case: usize) -> String {
    let mut rng = Stream::new(seed ^ (case as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15), label);
    let mut bytes = doc.as_bytes().to_vec();
    for _ in 0..1 + rng.below(4) {
        mutate_once(&mut bytes, &mut rng);
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Runs `cases` mutants of the `seeds` documents through `check`, which returns
/// `Ok(true)` when the parser accepted the input (and the accepted value passed its
/// sanity checks), `Ok(false)` when it rejected it with a clear error, and `Err(why)`
/// when the outcome is wrong. Panics (with the offending input) on a wrong outcome or a
/// panic inside the parser.
pub fn run(label: &str, seeds: &[String], cases: usize, check: impl Fn(&str) -> Result<bool, String>) -> Outcome {
    let mut out = Outcome::default();
    for case in 0..cases {
        let doc = mutant(&seeds[case % seeds.len()], 20261218, label, case);
        match catch_unwind(AssertUnwindSafe(|| check(&doc))) {
            Ok(Ok(true)) => out.accepted += 1,
            Ok(Ok(false)) => out.rejected += 1,
            Ok(Err(why)) => panic!("{label}, case {case}: {why}\n--- input ---\n{}", excerpt(&doc)),
            Err(_) => panic!("{label}, case {case}: the parser panicked\n--- input ---\n{}", excerpt(&doc)),
        }
        out.cases += 1;
    }
    out
}

fn excerpt(doc: &str) -> String {
    doc.chars().take(4000).collect()
}

/// Checks a rejection: exit status 2 and a message that says something.
pub fn clear(e: &lcv::Error) -> Result<bool, String> {
    let msg = e.to_string();
    if e.exit_code() != 2 {
        return Err(format!("rejected with exit status {} (bad input must exit 2): {msg}", e.exit_code()));
    }
    if let lcv::Error::Invalid { field, .. } = e {
        if field.is_empty() {
            return Err(format!("an invalid-field error without a field: {msg}"));
        }
    }
    if msg.trim().len() < 8 {
        return Err(format!("an error message that says nothing: `{msg}`"));
    }
    Ok(false)
}

/// Peak resident memory of this process (kB), from `/proc/self/status` (`VmHWM`), where
/// the system has it.
pub fn peak_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

//! File input and output that never leaves a half-written file and never writes over an
//! input: [`write_atomic`] writes a file to a temporary sibling, syncs it and renames it
//! over the target; [`write_dir_atomic`] does the same for a whole directory of files;
//! [`check_output_file`] and [`check_output_dir`] reject, before any work, an output path
//! that is of the wrong kind or that names one of the command's inputs; [`read_text`]
//! (every input file is read through it or [`read_text_limited`]) rejects a directory, a
//! device or other special file, a file above a size limit and a binary file as bad input.
//!
//! Temporary names hold the process id and a per-process counter, so two writers (two
//! processes, or two threads of one) never share one.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// Temporaries made by this process so far (the unique part of a temporary name besides the pid).
static TEMPORARIES: AtomicU64 = AtomicU64::new(0);

/// A fresh temporary sibling of `path`: `<name>.<pid>.<n>.<suffix>` (with a leading `.` for
/// `hidden`), unique per writer.
fn temp_sibling(path: &Path, hidden: bool, suffix: &str) -> PathBuf {
    let n = TEMPORARIES.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let dot = if hidden { "." } else { "" };
    path.with_file_name(format!("{dot}{name}.{}.{n}.{suffix}", std::process::id()))
}

/// Whether `name` is a temporary this module makes for a target named `target`
/// (`<target>.<pid>.<n>.tmp`, or `<target>.<pid>.tmp` from older builds).
pub fn is_temp_of(name: &str, target: &str) -> bool {
    is_temp_with(name, target, "tmp")
}

/// Whether `name` is `<target>.<digits>[.<digits>...].<suffix>`.
fn is_temp_with(name: &str, target: &str, suffix: &str) -> bool {
    let Some(rest) =
        name.strip_prefix(target).and_then(|r| r.strip_prefix('.')).and_then(|r| r.strip_suffix(suffix)).and_then(|r| r.strip_suffix('.'))
    else {
        return false;
    };
    !rest.is_empty() && rest.split('.').all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
}

/// Creates the parent directories of `path`; a parent that exists as a file is bad input.
fn create_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Some(file) = dir.ancestors().find(|a| !a.as_os_str().is_empty() && a.exists() && !a.is_dir()) {
            return Err(Error::invalid(path.display().to_string(), format!("{} is a file, not a directory", file.display())));
        }
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir.display().to_string(), e))?;
    }
    Ok(())
}

/// Checks that `path` can be written as a regular file: it does not exist, or it is a
/// regular file; none of its parents is a file. Errors name `field` and the path.
pub fn check_writable_file(field: &str, path: &Path) -> Result<()> {
    let shown = path.display();
    if let Ok(md) = std::fs::metadata(path) {
        if md.is_dir() {
            return Err(Error::invalid(field, format!("{shown} is a directory; give a file name")));
        }
        if !md.is_file() {
            return Err(Error::invalid(field, format!("{shown} exists and is not a regular file")));
        }
    }
    if let Some(file) = path.ancestors().skip(1).find(|a| !a.as_os_str().is_empty() && a.exists() && !a.is_dir()) {
        return Err(Error::invalid(field, format!("{shown}: {} is a file, not a directory", file.display())));
    }
    Ok(())
}

/// Whether two paths name the same existing file or directory (compared canonicalised;
/// `false` when either does not exist).
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Checks an output file path `out` (flag `field`) before any work: `-` (stdout) passes;
/// otherwise it must be writable as a regular file ([`check_writable_file`]) and must not
/// be one of `inputs` (flag, path; an input that is not an existing file, e.g. a built-in
/// formulation name, never matches). An output that does not exist yet is fine.
pub fn check_output_file(field: &str, out: &str, inputs: &[(&str, &str)]) -> Result<()> {
    if out == "-" {
        return Ok(());
    }
    check_writable_file(field, Path::new(out))?;
    check_not_input(field, out, inputs)
}

/// Checks that output `out` (flag `field`) is none of `inputs` (flag, path), comparing
/// canonicalised paths, and lies inside none of the inputs that are directories (a YOLO
/// label directory: a file written there would replace or join its inputs).
pub fn check_not_input(field: &str, out: &str, inputs: &[(&str, &str)]) -> Result<()> {
    // The nearest existing directory above `out` (which may not exist yet), canonicalised.
    let out_dir = Path::new(out)
        .ancestors()
        .skip(1)
        .map(|d| if d.as_os_str().is_empty() { Path::new(".") } else { d })
        .find_map(|d| std::fs::canonicalize(d).ok());
    for (flag, input) in inputs {
        if same_file(Path::new(out), Path::new(input)) {
            return Err(Error::invalid(field, format!("{out} is also the input {flag}; writing it would destroy the input")));
        }
        let inside = match (&out_dir, std::fs::canonicalize(input)) {
            (Some(o), Ok(i)) => i.is_dir() && o.starts_with(&i),
            _ => false,
        };
        if inside {
            return Err(Error::invalid(field, format!("{out} is inside the input directory {flag} ({input}); write it elsewhere")));
        }
    }
    Ok(())
}

/// Checks an output directory `dir` (flag `field`) that [`write_dir_atomic`] will replace:
/// it does not exist, or it is a directory holding only files named in `owned` (or
/// temporaries of them). Anything else (a file, a directory with other entries) is bad
/// input, so a mistyped `--out` never deletes unrelated files.
pub fn check_output_dir(field: &str, dir: &Path, owned: &[&str]) -> Result<()> {
    let shown = dir.display();
    if dir.file_name().is_none() {
        return Err(Error::invalid(field, format!("`{shown}` names no directory of its own; give a new directory")));
    }
    let md = match std::fs::metadata(dir) {
        Ok(md) => md,
        Err(_) => {
            return match dir.ancestors().skip(1).find(|a| !a.as_os_str().is_empty() && a.exists() && !a.is_dir()) {
                Some(file) => Err(Error::invalid(field, format!("{shown}: {} is a file, not a directory", file.display()))),
                None => Ok(()),
            };
        }
    };
    if !md.is_dir() {
        return Err(Error::invalid(field, format!("{shown} exists and is not a directory")));
    }
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(shown.to_string(), e))?;
    for e in entries {
        let e = e.map_err(|e| Error::io(shown.to_string(), e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let ours = owned.iter().any(|o| name == *o || is_temp_of(&name, o));
        if !ours || !e.file_type().is_ok_and(|t| t.is_file()) {
            return Err(Error::invalid(
                field,
                format!(
                    "{shown} holds `{name}`, which this command did not write; give a new directory (it replaces only {})",
                    owned.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

/// Most symbolic links followed from one path by [`write_atomic`] (as Linux's `ELOOP`).
const MAX_LINKS: usize = 40;

/// The path a chain of symbolic links starting at `path` ends at (`path` itself when it is
/// no link; a link to a file that does not exist yet ends at that file's path). A chain
/// longer than [`MAX_LINKS`] (a loop) is bad input.
fn resolve_links(path: &Path) -> Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Ok(md) if md.file_type().is_symlink() => {
                let target = std::fs::read_link(&p).map_err(|e| Error::io(p.display().to_string(), e))?;
                p = match p.parent() {
                    Some(dir) if target.is_relative() => dir.join(target),
                    _ => target,
                };
            }
            _ => return Ok(p),
        }
    }
    Err(Error::invalid(path.display().to_string(), format!("more than {MAX_LINKS} symbolic links (a loop?)")))
}

/// Writes `bytes` to `path` atomically (a fresh temporary file in the same directory,
/// synced to disk, then renamed over the target), creating parent directories. A path
/// that is a symbolic link writes the file the link points to (the temporary beside that
/// file, renamed onto it), so the link stays. A target that is a directory or a special
/// file is bad input.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let path = resolve_links(path.as_ref())?;
    let path = path.as_path();
    let shown = path.display().to_string();
    check_writable_file("output", path)?;
    create_parent(path)?;
    let tmp = temp_sibling(path, false, "tmp");
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|_| f.sync_all()))
        .and_then(|_| std::fs::rename(&tmp, path));
    written.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(&shown, e)
    })
}

/// Replaces directory `dir` by one holding exactly `files` (name, contents): the files are
/// written and synced in a fresh hidden sibling directory, which is then renamed to `dir`
/// (an existing `dir` is first renamed aside and removed after). Readers see the old
/// directory, or for an instant none, or the new one: never files of two writes mixed.
/// Call [`check_output_dir`] first: an existing `dir` is removed whole. Leftovers of an
/// earlier writer killed in the middle (hidden siblings `.<dir>.<pid>.<n>.tmp`/`.old`)
/// are removed.
pub fn write_dir_atomic(dir: &Path, files: &[(&str, &[u8])]) -> Result<()> {
    use std::io::Write;
    create_parent(dir)?;
    let stage = temp_sibling(dir, true, "tmp");
    let io = |p: &Path| {
        let p = p.display().to_string();
        move |e| Error::io(p, e)
    };
    std::fs::create_dir(&stage).map_err(io(&stage))?;
    let staged = (|| -> Result<()> {
        for (name, bytes) in files {
            let p = stage.join(name);
            let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(&p).map_err(io(&p))?;
            f.write_all(bytes).and_then(|_| f.sync_all()).map_err(io(&p))?;
        }
        if dir.exists() {
            let old = temp_sibling(dir, true, "old");
            std::fs::rename(dir, &old).map_err(io(dir))?;
            std::fs::rename(&stage, dir).map_err(io(dir))?;
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        } else {
            std::fs::rename(&stage, dir).map_err(io(dir))?;
        }
        Ok(())
    })();
    if staged.is_err() {
        let _ = std::fs::remove_dir_all(&stage);
        return staged;
    }
    remove_stale_siblings(dir);
    Ok(())
}

/// Removes the hidden temporaries `.<name>.<pid>.<n>.tmp` / `.old` beside `dir` that a
/// killed [`write_dir_atomic`] left (best effort).
fn remove_stale_siblings(dir: &Path) {
    let (Some(parent), Some(name)) = (dir.parent(), dir.file_name()) else { return };
    let parent = if parent.as_os_str().is_empty() { Path::new(".") } else { parent };
    let hidden = format!(".{}", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(parent) else { return };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let stale = is_temp_with(&n, &hidden, "tmp") || is_temp_with(&n, &hidden, "old");
        if stale && e.file_type().is_ok_and(|t| t.is_dir()) {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Removes the temporaries `<target>.<pid>[.<n>].tmp` of [`write_atomic`] for each of
/// `targets` in `dir` that a killed writer left (best effort); returns how many it removed.
pub fn remove_stale_temps(dir: &Path, targets: &[&str]) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    let mut removed = 0;
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if targets.iter().any(|t| is_temp_of(&n, t)) && e.file_type().is_ok_and(|t| t.is_file()) && std::fs::remove_file(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Largest input file the commands read whole (bytes): 256 MiB, well above any instance,
/// timing set, results table or detection log they write, far below what would exhaust
/// memory. Formulations have their own, smaller limit ([`MAX_FORMULATION_BYTES`]).
pub const MAX_INPUT_BYTES: u64 = 256 << 20;

/// Largest formulation file (TOML, single belt or network) read (bytes): 16 MiB. A
/// formulation is a short file; `lcv serve` must not let a client make it read a huge one.
pub const MAX_FORMULATION_BYTES: u64 = 16 << 20;

/// Checks, without reading it, that `path` is an input file that may be read whole: it
/// exists and is a regular file (after following links; not a directory, device, pipe
/// or socket) of at most `limit` bytes. Errors name the path.
pub fn check_input_file(path: &Path, limit: u64) -> Result<()> {
    let shown = path.display().to_string();
    let md = std::fs::metadata(path).map_err(|e| Error::io(&shown, e))?;
    if md.is_dir() {
        return Err(Error::invalid(shown, "is a directory; expected a file"));
    }
    if !md.is_file() {
        return Err(Error::invalid(shown, "is not a regular file (a device, pipe or socket?); expected a file"));
    }
    if md.len() > limit {
        return Err(Error::invalid(shown, format!("is {} bytes, beyond the limit of {limit} bytes for this input", md.len())));
    }
    Ok(())
}

/// Reads a whole text file of at most `limit` bytes, naming it in the error: a
/// directory, a special file (a device such as `/dev/zero`, a pipe), a file above
/// `limit` ([`check_input_file`]; also one that grows past it while read) is bad input
/// ([`Error::Invalid`]), and so is a file that is not UTF-8 text ([`Error::Parse`]).
pub fn read_text_limited(path: impl AsRef<Path>, limit: u64) -> Result<String> {
    use std::io::Read;
    let path = path.as_ref();
    let shown = path.display().to_string();
    check_input_file(path, limit)?;
    let file = std::fs::File::open(path).map_err(|e| Error::io(&shown, e))?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes).map_err(|e| Error::io(&shown, e))?;
    if bytes.len() as u64 > limit {
        return Err(Error::invalid(shown, format!("grew beyond the limit of {limit} bytes for this input while read")));
    }
    String::from_utf8(bytes).map_err(|e| {
        Error::parse(shown, format!("not UTF-8 text (a binary file?): invalid byte at offset {}", e.utf8_error().valid_up_to()))
    })
}

/// Reads a whole input text file: [`read_text_limited`] with [`MAX_INPUT_BYTES`].
pub fn read_text(path: impl AsRef<Path>) -> Result<String> {
    read_text_limited(path, MAX_INPUT_BYTES)
}

#[cfg(test)]
mod tests {
    use super::is_temp_of;

    #[test]
    fn temporaries_are_recognised_by_their_target() {
        assert!(is_temp_of("log.json.123.4.tmp", "log.json"));
        assert!(is_temp_of("log.json.123.tmp", "log.json"));
        assert!(!is_temp_of("log.json", "log.json"));
        assert!(!is_temp_of("log.json.tmp", "log.json"));
        assert!(!is_temp_of("log.json.12a.tmp", "log.json"));
        assert!(!is_temp_of("steps.csv.1.2.tmp", "log.json"));
        assert!(super::is_temp_with(".run.7.0.old", ".run", "old"));
        assert!(!super::is_temp_with(".run.x.old", ".run", "old"));
    }

    #[test]
    fn inputs_are_regular_files_within_the_limit() {
        use crate::error::Error;
        let d = std::env::temp_dir().join(format!("lcv-io-read-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let f = d.join("eleven.txt");
        std::fs::write(&f, "0123456789\n").unwrap();
        assert_eq!(super::read_text_limited(&f, 11).unwrap(), "0123456789\n");
        let shown = f.display().to_string();
        assert!(matches!(super::read_text_limited(&f, 10), Err(Error::Invalid { field, .. }) if field == shown));
        // A device (empty, so only its kind can refuse it) and a directory.
        assert!(matches!(super::read_text("/dev/null"), Err(Error::Invalid { field, .. }) if field == "/dev/null"));
        assert!(matches!(super::read_text(&d), Err(Error::Invalid { .. })));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn writing_through_a_symbolic_link_writes_its_target() {
        let d = std::env::temp_dir().join(format!("lcv-io-link-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("real")).unwrap();
        std::fs::write(d.join("real/out.json"), "old").unwrap();
        std::os::unix::fs::symlink("real/out.json", d.join("link.json")).unwrap();
        std::os::unix::fs::symlink(d.join("link.json"), d.join("link2.json")).unwrap();
        super::write_atomic(d.join("link2.json"), b"new").unwrap();
        assert!(std::fs::symlink_metadata(d.join("link.json")).unwrap().file_type().is_symlink());
        assert!(std::fs::symlink_metadata(d.join("link2.json")).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read_to_string(d.join("real/out.json")).unwrap(), "new");
        // A dangling link: the file it names is created.
        std::os::unix::fs::symlink("real/new.json", d.join("dangling.json")).unwrap();
        super::write_atomic(d.join("dangling.json"), b"made").unwrap();
        assert_eq!(std::fs::read_to_string(d.join("real/new.json")).unwrap(), "made");
        // A loop is bad input.
        std::os::unix::fs::symlink("b", d.join("a")).unwrap();
        std::os::unix::fs::symlink("a", d.join("b")).unwrap();
        assert!(matches!(super::write_atomic(d.join("a"), b"x"), Err(crate::error::Error::Invalid { .. })));
        let _ = std::fs::remove_dir_all(&d);
    }
}

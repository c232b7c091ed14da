//! Errors of the toolkit: every one names what was wrong and why.

use std::fmt;

/// Result with the toolkit's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// An error a user can act on.
#[derive(Debug)]
pub enum Error {
    /// A field of an input document is invalid: `field` is its path (`stations[1].end_m`).
    Invalid {
        /// Path of the offending field.
        field: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A file could not be parsed (TOML, JSON, CSV); `what` says where and why.
    Parse {
        /// The file.
        path: String,
        /// Parser message, with the line where known.
        what: String,
    },
    /// Reading or writing a file failed.
    Io {
        /// The file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A computation failed (e.g. a solver could not be set up).
    Failed(String),
}

impl Error {
    /// An invalid field.
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid { field: field.into(), reason: reason.into() }
    }

    /// A parse error in `path`.
    pub fn parse(path: impl Into<String>, what: impl fmt::Display) -> Self {
        Error::Parse { path: path.into(), what: what.to_string() }
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }

    /// The same error with the field of an [`Error::Invalid`] renamed by `rename` (to place
    /// it in an enclosing document: `field` -> `entries[3].field`); other errors unchanged.
    pub fn in_field(self, rename: impl FnOnce(&str) -> String) -> Self {
        match self {
            Error::Invalid { field, reason } => Error::Invalid { field: rename(&field), reason },
            other => other,
        }
    }

    /// Process exit status: 2 for bad input (including a path that is missing, of the wrong
    /// kind, unreadable or not text), 1 for anything else.
    pub fn exit_code(&self) -> i32 {
        use std::io::ErrorKind as K;
        match self {
            Error::Invalid { .. } | Error::Parse { .. } => 2,
            Error::Io { source, .. }
                if matches!(
                    source.kind(),
                    K::NotFound | K::IsADirectory | K::NotADirectory | K::InvalidData | K::PermissionDenied | K::AlreadyExists
                ) =>
            {
                2
            }
            _ => 1,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Invalid { field, reason } => write!(f, "{field}: {reason}"),
            Error::Parse { path, what } => write!(f, "{path}: {what}"),
            Error::Io { path, source } => write!(f, "{path}: {source}"),
            Error::Failed(what) => write!(f, "{what}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Error;

    #[test]
    fn in_field_renames_only_an_invalid_field() {
        let e = Error::invalid("start[3]", "NaN").in_field(|f| format!("entries[1].{f}"));
        assert_eq!(e.to_string(), "entries[1].start[3]: NaN");
        let p = Error::parse("a.json", "bad").in_field(|f| format!("x.{f}"));
        assert_eq!(p.to_string(), "a.json: bad");
    }
}

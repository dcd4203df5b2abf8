//! The error values of the core crate; every other crate wraps these.

use std::fmt;
use std::path::PathBuf;

/// `Result` with the core [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong in imost: each variant names the file, line or key it is about.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file exists but its content is malformed.
    #[error("{}", Location { path, line: *line, column: column.as_deref() }.with(message))]
    Parse {
        path: PathBuf,
        /// 1-based line in the file, where the format has lines.
        line: Option<u64>,
        /// Column name (CSV) or key (TOML) within the line.
        column: Option<String>,
        message: String,
    },
    /// A configuration value is missing, unknown or out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Data of the wrong shape reached a component.
    #[error("shape mismatch in {what}: expected {expected}, found {found}")]
    Shape { what: String, expected: String, found: String },
    /// Input that is well-formed but cannot be used (NaN features, empty batch, ...).
    #[error("{0}")]
    InvalidInput(String),
    /// An inference backend failed; `backend` names it.
    #[error("{backend} backend: {message}")]
    Backend { backend: &'static str, message: String },
}

impl Error {
    /// An I/O error about `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }

    /// A parse error about `path`, with an optional line and column.
    pub fn parse(
        path: impl Into<PathBuf>,
        line: Option<u64>,
        column: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        Self::Parse { path: path.into(), line, column: column.map(str::to_owned), message: message.into() }
    }

    /// A shape mismatch.
    pub fn shape(what: impl Into<String>, expected: impl fmt::Display, found: impl fmt::Display) -> Self {
        Self::Shape { what: what.into(), expected: expected.to_string(), found: found.to_string() }
    }
}

struct Location<'a> {
    path: &'a PathBuf,
    line: Option<u64>,
    column: Option<&'a str>,
}

impl Location<'_> {
    fn with(&self, message: &str) -> String {
        let mut out = self.path.display().to_string();
        if let Some(line) = self.line {
            out.push_str(&format!(" line {line}"));
        }
        if let Some(column) = self.column {
            out.push_str(&format!(", column `{column}`"));
        }
        out.push_str(": ");
        out.push_str(message);
        out
    }
}

/// A bad configuration value, named by its dotted TOML key (`memory.capacity`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}`{key}`: {message}", origin.as_ref().map(|o| format!("{o}: ")).unwrap_or_default())]
pub struct ConfigError {
    /// The file or source the configuration came from, when known.
    pub origin: Option<String>,
    /// Dotted path of the offending key; empty for the document itself.
    pub key: String,
    pub message: String,
}

impl ConfigError {
    /// A bad value at `key` (relative to the component's own table).
    pub fn invalid(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { origin: None, key: key.into(), message: message.into() }
    }

    /// Prefixes the key with the table the component lives in (`memory` + `capacity`).
    pub fn in_table(mut self, table: &str) -> Self {
        self.key = if self.key.is_empty() { table.to_owned() } else { format!("{table}.{}", self.key) };
        self
    }

    /// Records which file the configuration came from.
    pub fn from_origin(mut self, origin: impl Into<String>) -> Self {
        self.origin = Some(origin.into());
        self
    }
}

/// Checks that `value` is finite and strictly positive, as a config check.
pub fn require_positive(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(key, format!("must be a positive number, found {value}")))
    }
}

/// Checks that `value` is finite and zero or positive, as a config check.
pub fn require_non_negative(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(key, format!("must be zero or positive, found {value}")))
    }
}

/// Checks that `value` is at least `min`, as a config check.
pub fn require_at_least(key: &str, value: usize, min: usize) -> Result<(), ConfigError> {
    if value >= min { Ok(()) } else { Err(ConfigError::invalid(key, format!("must be at least {min}, found {value}"))) }
}

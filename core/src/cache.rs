//! The user's cache folder, outside any clone: what the project's xtasks fetch from
//! package registries (sample recordings, wheels, native libraries) lives there once per
//! machine, so a fresh clone or a CI run fetches nothing it already has.

use std::path::PathBuf;

use crate::{Error, Result};

/// The cache: `$IMOST_CACHE`, else `$XDG_CACHE_HOME/imost`, else `~/.cache/imost`.
pub fn dir() -> Result<PathBuf> {
    if let Some(dir) = std::env::var_os("IMOST_CACHE") {
        return Ok(PathBuf::from(dir));
    }
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME") {
        return Ok(PathBuf::from(dir).join("imost"));
    }
    let home = std::env::var_os("HOME")
        .ok_or_else(|| Error::InvalidInput("neither IMOST_CACHE nor HOME is set: no cache folder".into()))?;
    Ok(PathBuf::from(home).join(".cache/imost"))
}

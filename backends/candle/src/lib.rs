//! The candle backend: pure Rust, always built, the default. Holds learners whose
//! tensors live on candle's CPU device.

pub mod mlp;
pub mod wvn_mlp;

pub use wvn_mlp::{WvnMlp, WvnMlpConfig};

/// Errors of the candle backend.
#[derive(Debug, thiserror::Error)]
pub enum CandleError {
    #[error(transparent)]
    Core(#[from] imost_core::Error),
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

impl From<CandleError> for imost_core::Error {
    fn from(e: CandleError) -> Self {
        match e {
            CandleError::Core(core) => core,
            CandleError::Candle(c) => imost_core::Error::Backend { backend: "candle", message: c.to_string() },
        }
    }
}

/// `Result` of the candle backend.
pub type Result<T, E = CandleError> = std::result::Result<T, E>;

/// Backends a learner config may name, and whether this build has them.
pub(crate) fn check_backend(name: &str) -> std::result::Result<(), imost_core::ConfigError> {
    match name {
        "candle" => Ok(()),
        "burn" | "tch" => Err(imost_core::ConfigError::invalid(
            "backend",
            format!(
                "imost was built without the `{name}` backend; rebuild with `--features {name}` where it is offered, or use `candle`"
            ),
        )),
        other => Err(imost_core::ConfigError::invalid(
            "backend",
            format!("unknown backend `{other}`; known backends: candle, burn, tch"),
        )),
    }
}

//! The candle backend: pure Rust, always built, the default. Implements the learners
//! defined in `imost-learners` on candle's CPU device and registers them under
//! `backend = "candle"`.

pub mod adam;
pub mod imost_vae;
pub mod mlp;
pub mod wvn_mlp;

use imost_learners::{ImostVaeConfig, WvnMlpConfig};

pub use imost_vae::ImostVae;
pub use wvn_mlp::WvnMlp;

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

imost_learners::register_network!("wvn_mlp", "candle", WvnMlpConfig, |config, inputs, seed| {
    Ok(config.learner(WvnMlp::new(config.clone(), inputs, seed)?, "candle"))
});
imost_learners::register_network!("imost_vae", "candle", ImostVaeConfig, |config, inputs, seed| {
    Ok(config.learner(ImostVae::new(config.clone(), inputs, seed)?, "candle"))
});

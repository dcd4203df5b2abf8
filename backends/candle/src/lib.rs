//! The candle backend: pure Rust, always built, the default. Implements the learners
//! defined in `imost-learners` on candle's CPU device and registers them under
//! `backend = "candle"`.

pub mod adam;
pub mod imost_vae;
pub mod mlp;
pub mod wvn_mlp;

use imost_learners::{BackendName, LearnerSpec};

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

fn build(spec: &LearnerSpec, inputs: usize, seed: u64) -> imost_core::Result<Box<dyn imost_core::Learner>> {
    imost_learners::build_learner(
        BackendName::Candle,
        spec,
        |c| Ok(WvnMlp::new(c.clone(), inputs, seed)?),
        |c| Ok(ImostVae::new(c.clone(), inputs, seed)?),
    )
}

imost_learners::register_backend!(BackendName::Candle, build);

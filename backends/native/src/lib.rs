//! The native backend: the learners defined in `imost-learners` with their forward and
//! backward passes written out by hand, on ndarray's matrix products (matrixmultiply's
//! kernels), registered under `backend = "native"`. Pure Rust and always built.
//!
//! The networks are a few small dense layers; a general autodiff graph spends most of a
//! step allocating and walking its nodes, so here each gradient is one expression of
//! the chain rule over buffers the forward pass keeps. The conformance suite holds it
//! to candle's loss curves and predictions.

pub mod adam;
pub mod dense;
pub mod imost_vae;
pub mod wvn_mlp;

use imost_learners::{ImostVaeConfig, WvnMlpConfig};

pub use imost_vae::ImostVae;
pub use wvn_mlp::WvnMlp;

imost_learners::register_network!("wvn_mlp", "native", WvnMlpConfig, |config, inputs, seed| {
    Ok(config.learner(WvnMlp::new(config.clone(), inputs, seed)?, "native"))
});
imost_learners::register_network!("imost_vae", "native", ImostVaeConfig, |config, inputs, seed| {
    Ok(config.learner(ImostVae::new(config.clone(), inputs, seed)?, "native"))
});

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

use imost_learners::{BackendName, LearnerSpec};

pub use imost_vae::ImostVae;
pub use wvn_mlp::WvnMlp;

fn build(spec: &LearnerSpec, inputs: usize, seed: u64) -> imost_core::Result<Box<dyn imost_core::Learner>> {
    imost_learners::build_learner(
        BackendName::Native,
        spec,
        |c| WvnMlp::new(c.clone(), inputs, seed),
        |c| ImostVae::new(c.clone(), inputs, seed),
    )
}

imost_learners::register_backend!(BackendName::Native, build);

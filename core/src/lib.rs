//! The contracts of imost: the component traits, the types they exchange, the
//! geometry of footprint supervision, the metrics, the walk format and the config registry.
//!
//! This crate depends on no inference backend; `backends/*` depend on it, never the
//! reverse (checked by `cargo xtask tidy`).

pub mod annotator;
pub mod cache;
pub mod confidence;
pub mod config;
pub mod decision;
pub mod error;
pub mod extractor;
pub mod features;
pub mod footprint;
pub mod geometry;
pub mod init;
pub mod learner;
pub mod mask;
pub mod memory;
pub mod metrics;
pub mod model;
pub mod node;
pub mod refiner;
pub mod resolution;
pub mod walk;

pub use annotator::Annotator;
pub use error::{ConfigError, Error, Result};
pub use extractor::FeatureExtractor;
pub use features::FeatureMap;
pub use footprint::{FootprintParams, FootprintPrompts};
pub use geometry::{PinholeCamera, Pose};
/// The `image` crate, so plugins use the same version as the core types.
pub use image;
pub use image::RgbImage;
pub use learner::{Learner, NamedTensor, TrainReport};
pub use mask::{Label, Mask, ScoreMap};
pub use memory::{ClusterSummary, Memory, MemoryEvent};
pub use node::{ImageNode, NodeId, NodeStats, PixelSamples};
pub use refiner::{RefineGuide, Refiner};

/// Registers a plugin's config type under one kind string (typetag and the registry):
///
/// ```text
/// #[imost_core::plugin("fifo", "first in, first out, uniform sampling")]
/// impl MemoryConfig for FifoConfig { fn build(&self, ctx: &BuildContext) -> … }
/// ```
pub use imost_macros::plugin;

/// Re-exports used by [`plugin`]'s expansion, so plugin crates need no direct
/// `inventory` dependency.
#[doc(hidden)]
pub mod __private {
    pub use inventory;
}

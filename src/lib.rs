//! imost: continual self-supervised traversability learning for legged robots (IMOST).
//!
//! This facade crate links every plugin crate it depends on (so their registrations
//! survive the linker; see `build.rs`) and re-exports the crates users call: the online
//! loop ([`pipeline::run`], with [`report`], [`overlay`] and [`checkpoint`]), the
//! ablation runner ([`ablation`]), the simulator, the import and the plugin families.
//! The `imost` binary is its command line.

pub use imost_ablation as ablation;
pub use imost_pipeline as pipeline;
pub use imost_pipeline::{checkpoint, decision, overlay, report};
/// The visual log as a rerun recording (feature `rerun`).
#[cfg(feature = "rerun")]
pub use imost_rerun as rerun;

pub use imost_annotators as annotators;
pub use imost_core as core;
pub use imost_extractors as extractors;
pub use imost_imaging as imaging;
pub use imost_import as import;
pub use imost_learners as learners;
pub use imost_memories as memories;
pub use imost_sim as sim;

// Every plugin crate in Cargo.toml's dependencies, linked so that its registrations
// survive the linker (build.rs writes the list from the manifest).
include!(concat!(env!("OUT_DIR"), "/plugins.rs"));

/// The configuration `imost demo` runs when none is given: `configs/imost-embedded.toml`.
pub const DEFAULT_CONFIG: &str = include_str!("../configs/imost-embedded.toml");

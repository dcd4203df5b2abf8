//! imost: continual self-supervised traversability learning for legged robots (IMOST).
//!
//! This facade crate links every plugin crate (so their registrations survive the
//! linker), runs the online loop of the paper on a walk ([`pipeline::run`]) and writes
//! what it measured ([`report`], [`overlay`]). The `imost` binary is its command line.

pub mod ablation;
pub mod checkpoint;
pub mod decision;
pub mod overlay;
pub mod pipeline;
pub mod report;

pub use imost_core as core;

// Plugin crates register themselves with inventory; a crate the final binary never
// references is dropped by the linker, so reference each one here.
pub use imost_annotators as annotators;
#[cfg(feature = "burn")]
pub use imost_burn as burn;
pub use imost_candle as candle;
pub use imost_extractors as extractors;
pub use imost_import as import;
pub use imost_learners as learners;
pub use imost_memories as memories;
pub use imost_memory_reservoir as memory_reservoir;
pub use imost_native as native;
#[cfg(feature = "ort")]
pub use imost_ort as ort;
pub use imost_sim as sim;
#[cfg(feature = "tch")]
pub use imost_tch as tch;

/// The configuration `imost demo` runs when none is given: `configs/imost-embedded.toml`.
pub const DEFAULT_CONFIG: &str = include_str!("../configs/imost-embedded.toml");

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

/// Has mimalloc keep freed memory for reuse instead of handing what stayed free for
/// 10 ms back to the kernel (`purge_delay` off). A frame takes longer than that, so each
/// frame's buffers came back as fresh pages the kernel zeroed: at 640×480 a fifth of the
/// online loop. Kept, the loop ran at 9.4–11.2 frames/s against 7.4–8.9 at the same
/// peak resident memory (docs/experiments/020). `MIMALLOC_PURGE_DELAY`, when set, wins.
/// It matters where mimalloc is the global allocator, as in the `imost` binary.
///
/// # Safety
/// mimalloc's options are not thread safe: call this before any other thread exists.
#[allow(unsafe_code)]
pub unsafe fn keep_freed_memory() {
    /// `mi_option_purge_delay`'s place in mimalloc 3's `mi_option_e`, which
    /// libmimalloc-sys does not name.
    const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: the caller guarantees that no other thread exists.
        unsafe { libmimalloc_sys::mi_option_set(PURGE_DELAY, -1) };
    }
}

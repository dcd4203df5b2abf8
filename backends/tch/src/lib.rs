//! The tch backend: the learners defined in `imost-learners` on libtorch (CPU), with
//! torch's own Adam, registered under `backend = "tch"`. Its code is behind this
//! crate's `libtorch` feature (the `imost` crate's `tch` feature), because building it
//! needs libtorch: `cargo xtask setup-libtorch` fetches it and prints the environment.

#[cfg(feature = "libtorch")]
mod learners;

#[cfg(feature = "libtorch")]
pub use learners::{ImostVae, WvnMlp};

/// libtorch itself, for the benchmarks that compare a kernel with torch's on the same
/// weights (HED's VGG16 in `cargo xtask bench hed`).
#[cfg(feature = "libtorch")]
pub use tch;

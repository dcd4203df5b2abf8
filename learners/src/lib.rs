//! Backend-neutral definitions of imost's learners: their configs (`kind = "wvn_mlp"`,
//! `kind = "imost_vae"`), initial weights, training batches, the weights file, and the
//! registry through which each backend crate (`backends/*`) offers its implementation.
//!
//! A learner config names its backend (`backend = "candle" | "native" | "burn" | "tch"`); the
//! config is validated here, and `build` hands it to the backend registered under that
//! name; the backend implements each learner's [`Network`] (its maths) and
//! [`NetworkLearner`] makes it a learner. Everything random (initial weights, pixel draws, the VAE's ε) is drawn here,
//! from the config seed, so every backend sees the same numbers and the
//! [`conformance`] suite can require their loss curves to agree.

pub mod adam;
pub mod batch;
pub mod conformance;
pub mod imost_vae;
pub mod network;
pub mod testing;
pub mod weights;
pub mod wvn_mlp;

use imost_core::{ConfigError, Learner};

pub use imost_vae::ImostVaeConfig;
pub use network::{Network, NetworkLearner, OptimiserState, build_learner};
pub use wvn_mlp::WvnMlpConfig;

/// The inference backends a learner config may name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendName {
    /// Pure Rust, always built: `backends/candle`.
    Candle,
    /// burn's ndarray backend with autodiff: `backends/burn`, cargo feature `burn`.
    Burn,
    /// libtorch through tch: `backends/tch`, cargo feature `tch`.
    Tch,
    /// Pure Rust, always built: hand-written forward and backward passes on ndarray,
    /// `backends/native`; the fastest on CPU, and the default.
    #[default]
    Native,
}

impl BackendName {
    pub const ALL: [BackendName; 4] = [BackendName::Candle, BackendName::Burn, BackendName::Tch, BackendName::Native];

    pub fn as_str(self) -> &'static str {
        match self {
            BackendName::Candle => "candle",
            BackendName::Burn => "burn",
            BackendName::Tch => "tch",
            BackendName::Native => "native",
        }
    }
}

impl std::fmt::Display for BackendName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A validated learner config with everything its backend needs to build it.
#[derive(Debug, Clone, PartialEq)]
pub enum LearnerSpec {
    WvnMlp(WvnMlpConfig),
    ImostVae(ImostVaeConfig),
}

impl LearnerSpec {
    pub fn backend(&self) -> BackendName {
        match self {
            LearnerSpec::WvnMlp(c) => c.backend,
            LearnerSpec::ImostVae(c) => c.backend,
        }
    }

    /// The same learner on another backend.
    pub fn on(&self, backend: BackendName) -> Self {
        let mut spec = self.clone();
        match &mut spec {
            LearnerSpec::WvnMlp(c) => c.backend = backend,
            LearnerSpec::ImostVae(c) => c.backend = backend,
        }
        spec
    }
}

/// What a backend crate registers with [`register_backend!`].
#[derive(Debug)]
pub struct BackendEntry {
    pub name: BackendName,
    /// Builds `spec` for `inputs` feature channels with weights from `seed`.
    pub build: fn(spec: &LearnerSpec, inputs: usize, seed: u64) -> imost_core::Result<Box<dyn Learner>>,
}

inventory::collect!(BackendEntry);

/// Registers a backend's builder; the crate must be linked (the `imost` binary's
/// `build.rs` links every path dependency).
#[macro_export]
macro_rules! register_backend {
    ($name:expr, $build:expr) => {
        $crate::__private::inventory::submit! {
            $crate::BackendEntry { name: $name, build: $build }
        }
    };
}

#[doc(hidden)]
pub mod __private {
    pub use inventory;
}

/// The backends linked into this build, candle first (the comparisons' reference).
pub fn linked_backends() -> Vec<BackendName> {
    let mut names: Vec<BackendName> = inventory::iter::<BackendEntry>.into_iter().map(|e| e.name).collect();
    names.sort();
    names.dedup();
    names
}

/// Builds `spec` on the backend it names; a backend this build lacks is an error
/// naming the cargo feature that adds it.
pub fn build(spec: &LearnerSpec, inputs: usize, seed: u64) -> Result<Box<dyn Learner>, ConfigError> {
    let backend = spec.backend();
    let entry = inventory::iter::<BackendEntry>.into_iter().find(|e| e.name == backend).ok_or_else(|| {
        ConfigError::invalid(
            "backend",
            format!(
                "imost was built without the `{backend}` backend: rebuild with `--features {backend}` \
                 (see the README), or use backend = \"candle\"; this build has: {}",
                linked_backends().iter().map(|b| b.as_str()).collect::<Vec<_>>().join(", ")
            ),
        )
    })?;
    (entry.build)(spec, inputs, seed).map_err(|e| ConfigError::invalid("", format!("cannot build the learner: {e}")))
}

//! Backend-neutral definitions of imost's learners: their configs (`kind = "wvn_mlp"`,
//! `kind = "imost_vae"`), initial weights, training batches, the weights file, and the
//! registry through which each backend crate (`backends/*`) offers its implementation.
//!
//! A learner config names its backend (`backend = "candle" | "native" | "burn" | "tch"`,
//! or any other a linked crate registers); the config is validated here, and `build`
//! hands it to the builder registered for that learner kind and backend
//! ([`register_network!`]); the backend implements each learner's [`Network`] (its
//! maths) and [`NetworkLearner`] makes it a learner. A new backend is a crate that
//! registers its networks, a new learner a crate with its config and networks: neither
//! edits this one. Everything random (initial weights, pixel draws, the VAE's ε) is drawn here,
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

use std::any::Any;
use std::borrow::Cow;

use imost_core::{ConfigError, Learner};

pub use imost_vae::ImostVaeConfig;
pub use network::{Network, NetworkLearner, OptimiserState};
pub use wvn_mlp::WvnMlpConfig;

/// A backend as configs name it (`backend = "native"`). The set is open: a backend crate
/// registers its networks under its own name ([`register_network!`]) and configs may
/// name it; the constants are the backends this workspace ships.
#[derive(Debug, Clone, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(transparent)]
pub struct BackendName(Cow<'static, str>);

impl BackendName {
    /// Pure Rust, always built: `backends/candle`; the comparisons' reference.
    pub const CANDLE: Self = Self(Cow::Borrowed("candle"));
    /// burn's ndarray backend with autodiff: `backends/burn`, cargo feature `burn`.
    pub const BURN: Self = Self(Cow::Borrowed("burn"));
    /// libtorch through tch: `backends/tch`, cargo feature `tch`.
    pub const TCH: Self = Self(Cow::Borrowed("tch"));
    /// Pure Rust, always built: hand-written forward and backward passes on ndarray,
    /// `backends/native`; the fastest on CPU, and the default.
    pub const NATIVE: Self = Self(Cow::Borrowed("native"));

    /// The backend called `name`, linked or not.
    pub fn new(name: impl Into<String>) -> Self {
        Self(Cow::Owned(name.into()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl Default for BackendName {
    fn default() -> Self {
        Self::NATIVE
    }
}

impl std::fmt::Display for BackendName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What a backend crate registers with [`register_network!`]: how it builds one learner
/// kind.
#[derive(Debug)]
pub struct NetworkEntry {
    /// The learner's `kind` (`"wvn_mlp"`).
    pub learner: &'static str,
    /// The backend's name (`"candle"`).
    pub backend: &'static str,
    pub build: BuildLearner,
}

/// Builds a learner from its config (the kind's config type, as `Any`) for `inputs`
/// feature channels with weights from `seed`.
pub type BuildLearner = fn(config: &dyn Any, inputs: usize, seed: u64) -> imost_core::Result<Box<dyn Learner>>;

inventory::collect!(NetworkEntry);

/// Registers how a backend builds a learner kind: `register_network!("wvn_mlp", "candle",
/// WvnMlpConfig, |config, inputs, seed| …)`, the closure returning the boxed learner
/// (usually [`NetworkLearner`] over the backend's [`Network`]). The crate must be linked
/// (the `imost` binary's `build.rs` links every path dependency).
#[macro_export]
macro_rules! register_network {
    ($learner:literal, $backend:literal, $config:ty, $build:expr) => {
        $crate::__private::inventory::submit! {
            $crate::NetworkEntry {
                learner: $learner,
                backend: $backend,
                build: |config, inputs, seed| {
                    let build: fn(&$config, usize, u64) -> imost_core::Result<Box<dyn imost_core::Learner>> = $build;
                    match config.downcast_ref::<$config>() {
                        Some(config) => build(config, inputs, seed),
                        None => Err(imost_core::Error::InvalidInput(format!(
                            "the {} backend's `{}` builder was handed another learner's config",
                            $backend, $learner
                        ))),
                    }
                },
            }
        }
    };
}

#[doc(hidden)]
pub mod __private {
    pub use inventory;
}

/// The backends linked into this build, candle first (the comparisons' reference), then
/// by name.
pub fn linked_backends() -> Vec<BackendName> {
    let mut names: Vec<&'static str> = inventory::iter::<NetworkEntry>.into_iter().map(|e| e.backend).collect();
    names.sort_by_key(|name| (*name != "candle", *name));
    names.dedup();
    names.into_iter().map(|name| BackendName(Cow::Borrowed(name))).collect()
}

/// Builds the learner `learner` (its kind) from `config` on `backend`; a backend this
/// build lacks, or one that does not implement the kind, is an error naming what would
/// (the cargo feature, the backends that do).
pub fn build<C: Any>(
    learner: &str,
    backend: &BackendName,
    config: &C,
    inputs: usize,
    seed: u64,
) -> Result<Box<dyn Learner>, ConfigError> {
    let entries = || inventory::iter::<NetworkEntry>.into_iter();
    let Some(entry) = entries().find(|e| e.learner == learner && e.backend == backend.as_str()) else {
        let names = |list: Vec<&str>| list.join(", ");
        let linked = linked_backends();
        if linked.contains(backend) {
            let with: Vec<&str> = entries().filter(|e| e.learner == learner).map(|e| e.backend).collect();
            return Err(ConfigError::invalid(
                "backend",
                format!("the `{backend}` backend has no `{learner}`; backends with it: {}", names(with)),
            ));
        }
        let linked = names(linked.iter().map(BackendName::as_str).collect());
        let shipped = [BackendName::BURN, BackendName::TCH].contains(backend);
        return Err(ConfigError::invalid(
            "backend",
            if shipped {
                format!(
                    "imost was built without the `{backend}` backend: rebuild with `--features {backend}` \
                     (see the README), or use backend = \"candle\"; this build has: {linked}"
                )
            } else {
                format!(
                    "no backend `{backend}` is linked into this build (a backend crate registers its name with \
                     `imost_learners::register_network!`); this build has: {linked}"
                )
            },
        ));
    };
    (entry.build)(config, inputs, seed).map_err(|e| ConfigError::invalid("", format!("cannot build the learner: {e}")))
}

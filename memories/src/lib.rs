//! Backend-free replay memories: the paper's incremental dynamic memory (IDM) and its
//! baselines (FIFO, WVN's unbounded graph).
//!
//! Each memory is a [`Memory`](imost_core::Memory) built from a typetag config and
//! registered for `imost list`; [`conformance`] is the suite every memory must pass.

pub mod conformance;
pub mod divergence;
pub mod fifo;
pub mod idm;
pub mod wvn;

pub use fifo::{Fifo, FifoConfig};
pub use idm::{Idm, IdmConfig};
pub use wvn::{WvnUnbounded, WvnUnboundedConfig};

use std::path::Path;

use imost_core::{Error, ImageNode, NodeId, Result};
use rand::{Rng, RngCore};

/// Uniform probabilities over `nodes`, the baselines' sampling distribution.
pub fn uniform_distribution<'a>(nodes: impl ExactSizeIterator<Item = &'a ImageNode>) -> Vec<(NodeId, f64)> {
    let p = 1.0 / nodes.len().max(1) as f64;
    nodes.map(|n| (n.id, p)).collect()
}

/// Writes a memory's state as JSON tagged with its kind and format version.
pub fn save_state<T: serde::Serialize>(path: &Path, kind: &str, state: &T) -> Result<()> {
    let document = serde_json::json!({ "kind": kind, "version": 1, "state": state });
    let text = serde_json::to_vec(&document)
        .map_err(|e| Error::InvalidInput(format!("cannot encode the {kind} memory: {e}")))?;
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Reads a state written by [`save_state`], refusing another kind or version.
pub fn load_state<T: serde::de::DeserializeOwned>(path: &Path, kind: &str) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let fail = |m: String| Error::parse(path, None, None, m);
    let document: serde_json::Value =
        serde_json::from_slice(&bytes).map_err(|e| fail(format!("not a memory state: {e}")))?;
    let found = document.get("kind").and_then(|k| k.as_str()).unwrap_or("?");
    if found != kind {
        return Err(fail(format!("holds a `{found}` memory, expected `{kind}`")));
    }
    if document.get("version").and_then(|v| v.as_u64()) != Some(1) {
        return Err(fail("unsupported memory state version, expected 1".into()));
    }
    serde_json::from_value(document["state"].clone()).map_err(|e| fail(format!("malformed {kind} state: {e}")))
}

/// Uniform draw of `count` nodes with replacement, the baselines' sampling policy.
pub fn sample_uniform<'a>(
    nodes: impl ExactSizeIterator<Item = &'a ImageNode> + Clone,
    count: usize,
    rng: &mut dyn RngCore,
) -> Vec<&'a ImageNode> {
    let len = nodes.len();
    if len == 0 {
        return Vec::new();
    }
    let all: Vec<&ImageNode> = nodes.collect();
    (0..count).map(|_| all[rng.random_range(0..len)]).collect()
}

/// The methods every single-cluster memory that samples uniformly shares (FIFO,
/// WVN's, reservoir): `sample`, `report_losses`, `len`, `clusters`, `memory_bytes` and
/// `sampling_distribution` over the node collection in field `$nodes` (anything whose
/// `iter()` gives `&ImageNode`, a `Vec` or a `VecDeque`), all in cluster 0. Invoke it
/// inside `impl Memory for …`, beside the policy's own `insert`, `save` and `load`.
#[macro_export]
macro_rules! uniform_single_cluster {
    ($nodes:ident) => {
        fn sample(&self, count: usize, rng: &mut dyn $crate::__private::RngCore) -> Vec<&$crate::__private::ImageNode> {
            $crate::sample_uniform(self.$nodes.iter(), count, rng)
        }

        fn report_losses(&mut self, _: &[($crate::__private::NodeId, f32)]) {}

        fn len(&self) -> usize {
            self.$nodes.len()
        }

        fn clusters(&self) -> Vec<$crate::__private::ClusterSummary> {
            vec![$crate::__private::ClusterSummary::of(0, self.$nodes.iter())]
        }

        fn memory_bytes(&self) -> usize {
            self.$nodes.iter().map($crate::__private::ImageNode::bytes).sum()
        }

        fn sampling_distribution(&self) -> Vec<($crate::__private::NodeId, f64)> {
            $crate::uniform_distribution(self.$nodes.iter())
        }
    };
}

/// Paths [`uniform_single_cluster!`] expands to, so a memory crate needs no more imports.
#[doc(hidden)]
pub mod __private {
    pub use imost_core::{ClusterSummary, ImageNode, NodeId};
    pub use rand::RngCore;
}

#[cfg(test)]
pub(crate) mod testing {
    use imost_core::node::{NodeStats, PixelSamples};
    use imost_core::{ImageNode, Label, Pose};

    /// A node at `travel_m` along the x axis with four pixels of one channel.
    pub fn node(id: u64, travel_m: f64) -> ImageNode {
        ImageNode {
            id,
            scene: "s".into(),
            world_from_base: Pose::translation(travel_m, 0.0, 0.45),
            travel_m,
            stats: NodeStats { mean: vec![1.0], std: vec![0.5], pixel_count: 2 },
            samples: PixelSamples::new(
                1,
                vec![0.0, 1.0, 2.0, 3.0],
                vec![Label::Traversable, Label::Traversable, Label::Unknown, Label::Unknown],
            )
            .expect("consistent toy samples"),
        }
    }
}

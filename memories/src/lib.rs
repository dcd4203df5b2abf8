//! Backend-free replay memories: the paper's baselines (FIFO, WVN's unbounded graph).
//!
//! Each memory is a [`Memory`](imost_core::Memory) built from a typetag config and
//! registered for `imost list`.

pub mod fifo;
pub mod wvn;

pub use fifo::{Fifo, FifoConfig};
pub use wvn::{WvnUnbounded, WvnUnboundedConfig};

use imost_core::ImageNode;
use rand::{Rng, RngCore};

/// Uniform draw of `count` nodes with replacement, the baselines' sampling policy.
fn sample_uniform<'a>(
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

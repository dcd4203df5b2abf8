//! `kind = "reservoir"`: a uniform random subset of everything seen (Vitter's
//! algorithm R), sampled uniformly. The worked example of a memory policy in its own crate.

use imost_core::config::{BuildContext, MemoryConfig};
use imost_core::{ConfigError, ImageNode, Memory, MemoryEvent, Result, init::rng_for};
use rand::Rng;

/// `kind = "reservoir"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReservoirConfig {
    /// Nodes kept. Default 150, the size of the paper's FIFO, for a fair comparison.
    pub capacity: usize,
}

impl Default for ReservoirConfig {
    fn default() -> Self {
        Self { capacity: 150 }
    }
}

#[imost_core::plugin("reservoir", "uniform random subset of the whole stream (algorithm R), uniform sampling")]
impl MemoryConfig for ReservoirConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Memory>, ConfigError> {
        imost_core::error::require_at_least("capacity", self.capacity, 1)?;
        Ok(Box::new(Reservoir { capacity: self.capacity, seed: ctx.seed, seen: 0, nodes: Vec::new() }))
    }
}

/// Every node seen so far had the same chance, capacity / seen, to be kept.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Reservoir {
    capacity: usize,
    seed: u64,
    seen: u64,
    nodes: Vec<ImageNode>,
}

impl Memory for Reservoir {
    fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent> {
        self.seen += 1;
        let (id, joined) = (node.id, MemoryEvent::Joined { node: node.id, cluster: 0, distance: None });
        if self.nodes.len() < self.capacity {
            self.nodes.push(node);
            return vec![joined];
        }
        // One RNG per insert, from the seed and the count: no RNG state to save.
        let slot = rng_for(self.seed ^ self.seen, "reservoir").random_range(0..self.seen);
        match self.nodes.get_mut(slot as usize) {
            Some(kept) => {
                let evicted = std::mem::replace(kept, node).id;
                vec![MemoryEvent::Evicted { node: evicted, cluster: 0 }, joined]
            }
            None => vec![MemoryEvent::Dropped {
                node: id,
                reason: format!("not drawn ({} of {} kept)", self.capacity, self.seen),
            }],
        }
    }

    imost_memories::uniform_single_cluster!(nodes);

    fn save(&self, path: &std::path::Path) -> Result<()> {
        imost_memories::save_state(path, "reservoir", self)
    }

    fn load(&mut self, path: &std::path::Path) -> Result<()> {
        *self = imost_memories::load_state(path, "reservoir")?;
        Ok(())
    }
}

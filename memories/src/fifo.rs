//! FIFO memory: the newest `capacity` nodes, sampled uniformly (the paper's "w/o IDM").

use std::collections::VecDeque;

use imost_core::config::{BuildContext, MemoryConfig};
use imost_core::error::require_at_least;
use imost_core::{ClusterSummary, ConfigError, ImageNode, Memory, MemoryEvent, NodeId};
use rand::RngCore;

/// `kind = "fifo"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FifoConfig {
    /// Nodes kept. Default 150, the paper's "w/o IDM" memory.
    pub capacity: usize,
}

impl Default for FifoConfig {
    fn default() -> Self {
        Self { capacity: 150 }
    }
}

#[typetag::serde(name = "fifo")]
impl MemoryConfig for FifoConfig {
    fn build(&self, _: &BuildContext) -> Result<Box<dyn Memory>, ConfigError> {
        require_at_least("capacity", self.capacity, 1)?;
        Ok(Box::new(Fifo::new(self.capacity)))
    }
}

imost_core::register_plugin!(
    Memory,
    "fifo",
    "first in, first out queue of `capacity` nodes, uniform sampling (paper: w/o IDM)"
);

/// The newest nodes up to a capacity; one cluster (id 0).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Fifo {
    capacity: usize,
    nodes: VecDeque<ImageNode>,
}

impl Fifo {
    /// A FIFO of `capacity` nodes (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self { capacity: capacity.max(1), nodes: VecDeque::with_capacity(capacity) }
    }
}

impl Memory for Fifo {
    fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent> {
        let mut events = Vec::with_capacity(2);
        if self.nodes.len() == self.capacity
            && let Some(oldest) = self.nodes.pop_front()
        {
            events.push(MemoryEvent::Evicted { node: oldest.id, cluster: 0 });
        }
        events.push(MemoryEvent::Joined { node: node.id, cluster: 0, distance: None });
        self.nodes.push_back(node);
        events
    }

    fn sample(&self, count: usize, rng: &mut dyn RngCore) -> Vec<&ImageNode> {
        crate::sample_uniform(self.nodes.iter(), count, rng)
    }

    fn report_losses(&mut self, _: &[(NodeId, f32)]) {}

    fn len(&self) -> usize {
        self.nodes.len()
    }

    fn clusters(&self) -> Vec<ClusterSummary> {
        vec![ClusterSummary::of(0, self.nodes.iter())]
    }

    fn memory_bytes(&self) -> usize {
        self.nodes.iter().map(ImageNode::bytes).sum()
    }

    fn sampling_distribution(&self) -> Vec<(NodeId, f64)> {
        crate::uniform_distribution(self.nodes.iter())
    }

    fn save(&self, path: &std::path::Path) -> imost_core::Result<()> {
        crate::save_state(path, "fifo", self)
    }

    fn load(&mut self, path: &std::path::Path) -> imost_core::Result<()> {
        let loaded: Self = crate::load_state(path, "fifo")?;
        if loaded.capacity != self.capacity {
            return Err(imost_core::Error::parse(
                path,
                None,
                Some("capacity"),
                format!("the saved memory has capacity {}, this one {}", loaded.capacity, self.capacity),
            ));
        }
        *self = loaded;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::node;
    use rand::SeedableRng;

    #[test]
    fn keeps_the_newest_and_reports_evictions() {
        let mut fifo = Fifo::new(2);
        assert!(matches!(fifo.insert(node(0, 0.0))[..], [MemoryEvent::Joined { node: 0, .. }]));
        fifo.insert(node(1, 1.0));
        let events = fifo.insert(node(2, 2.0));
        assert_eq!(
            events,
            vec![
                MemoryEvent::Evicted { node: 0, cluster: 0 },
                MemoryEvent::Joined { node: 2, cluster: 0, distance: None }
            ]
        );
        assert_eq!(fifo.len(), 2);
        assert_eq!(fifo.clusters()[0].nodes, vec![1, 2]);
    }

    #[test]
    fn samples_uniformly_from_what_it_holds() {
        let mut fifo = Fifo::new(3);
        for id in 0..5 {
            fifo.insert(node(id, id as f64));
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let mut counts = [0usize; 5];
        for n in fifo.sample(3000, &mut rng) {
            counts[n.id as usize] += 1;
        }
        assert_eq!(&counts[..2], &[0, 0]);
        // Each of three nodes expects 1000 draws; ±150 is beyond 5 standard deviations.
        assert!(counts[2..].iter().all(|&c| c.abs_diff(1000) < 150), "{counts:?}");
        assert!(Fifo::new(1).sample(4, &mut rng).is_empty());
    }

    #[test]
    fn zero_capacity_is_a_config_error() {
        let err = FifoConfig { capacity: 0 }
            .build(&BuildContext { seed: 0, feature_channels: 1 })
            .err()
            .expect("capacity 0 must be refused");
        assert_eq!(err.key, "capacity");
    }
}

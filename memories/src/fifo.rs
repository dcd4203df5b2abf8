//! FIFO memory: the newest `capacity` nodes, sampled uniformly (the paper's "w/o IDM").

use std::collections::VecDeque;

use imost_core::config::{BuildContext, MemoryConfig};
use imost_core::error::require_at_least;
use imost_core::{ConfigError, ImageNode, Memory, MemoryEvent};

use crate::idm::{Idm, IdmConfig};

/// `kind = "fifo"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FifoConfig {
    /// Nodes kept. Default 150, the paper's "w/o IDM" memory.
    pub capacity: usize,
    /// The budget of an IDM with these settings (`match_idm = { lambda = 1.0 }`), fed the
    /// same nodes in the same run: after every insert the FIFO holds as many nodes as
    /// that IDM does, and `capacity` is not used. Default: none.
    pub match_idm: Option<IdmConfig>,
}

impl Default for FifoConfig {
    fn default() -> Self {
        Self { capacity: 150, match_idm: None }
    }
}

#[imost_core::plugin(
    "fifo",
    "first in, first out queue of `capacity` nodes (or of an IDM's budget, `match_idm`), uniform sampling (paper: w/o IDM)"
)]
impl MemoryConfig for FifoConfig {
    fn build(&self, _: &BuildContext) -> Result<Box<dyn Memory>, ConfigError> {
        require_at_least("capacity", self.capacity, 1)?;
        let mut fifo = Fifo::new(self.capacity);
        if let Some(idm) = &self.match_idm {
            idm.validate().map_err(|e| ConfigError::invalid(format!("match_idm.{}", e.key), e.message))?;
            fifo.shadow = Some(Idm::new(idm.clone()));
        }
        Ok(Box::new(fifo))
    }
}

/// The newest nodes up to a capacity; one cluster (id 0).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Fifo {
    capacity: usize,
    nodes: VecDeque<ImageNode>,
    /// The IDM whose budget this FIFO follows (`match_idm`): it sees every insert and
    /// decides only how many nodes the FIFO keeps.
    #[serde(default)]
    shadow: Option<Idm>,
}

impl Fifo {
    /// A FIFO of `capacity` nodes (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self { capacity: capacity.max(1), nodes: VecDeque::with_capacity(capacity), shadow: None }
    }

    /// A FIFO that holds as many nodes as an IDM with `config` fed the same nodes.
    pub fn matching(config: IdmConfig) -> Self {
        Self { shadow: Some(Idm::new(config)), ..Self::new(1) }
    }
}

impl Memory for Fifo {
    fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent> {
        let mut events = Vec::with_capacity(2);
        let budget = match &mut self.shadow {
            Some(idm) => {
                idm.insert(node.clone());
                idm.len()
            }
            None => self.capacity,
        };
        // Room for the new node within the budget (an IDM's may also shrink).
        while self.nodes.len() >= budget.max(1)
            && let Some(oldest) = self.nodes.pop_front()
        {
            events.push(MemoryEvent::Evicted { node: oldest.id, cluster: 0 });
        }
        events.push(MemoryEvent::Joined { node: node.id, cluster: 0, distance: None });
        self.nodes.push_back(node);
        events
    }

    // memory_bytes counts the FIFO's own nodes: a `match_idm` shadow is bookkeeping for
    // the comparison, not memory the learner draws from.
    crate::uniform_single_cluster!(nodes);

    fn save(&self, path: &std::path::Path) -> imost_core::Result<()> {
        crate::save_state(path, "fifo", self)
    }

    fn load(&mut self, path: &std::path::Path) -> imost_core::Result<()> {
        let loaded: Self = crate::load_state(path, "fifo")?;
        if loaded.shadow.is_some() != self.shadow.is_some() {
            return Err(imost_core::Error::parse(
                path,
                None,
                Some("match_idm"),
                "the saved memory and this one differ in whether they follow an IDM's budget",
            ));
        }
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
    fn a_matched_fifo_holds_what_the_idm_holds_and_keeps_the_newest() {
        use crate::conformance::synthetic_node;
        let config = IdmConfig { capacity: 2, ..IdmConfig::default() };
        let (mut fifo, mut idm) = (Fifo::matching(config.clone()), Idm::new(config));
        // Three groups of far-apart features: three clusters, each full at n_max = 2.
        for id in 0..9u64 {
            let group = [0, 0, 0, 1, 1, 1, 2, 2, 2][id as usize] as f32;
            let node = synthetic_node(id, &[5.0 * group + 0.01 * id as f32, 1.0], 0.5, 32);
            fifo.insert(node.clone());
            idm.insert(node);
            assert_eq!(fifo.len(), idm.len(), "after node {id}");
        }
        assert_eq!(fifo.len(), 6, "three clusters of two");
        // The newest nodes, whatever the IDM kept.
        assert_eq!(fifo.clusters()[0].nodes, (3..9).collect::<Vec<u64>>());
        let dir = std::env::temp_dir().join(format!("imost-fifo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        fifo.save(&dir.join("m.json")).unwrap();
        let mut plain = Fifo::new(150);
        let message = plain.load(&dir.join("m.json")).unwrap_err().to_string();
        let mut again = Fifo::matching(IdmConfig { capacity: 2, ..IdmConfig::default() });
        again.load(&dir.join("m.json")).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(message.contains("match_idm"), "{message}");
        assert_eq!(again.len(), 6);
        let bad =
            FifoConfig { match_idm: Some(IdmConfig { lambda: -1.0, ..IdmConfig::default() }), ..FifoConfig::default() }
                .build(&BuildContext { seed: 0, feature_channels: 1 })
                .err()
                .expect("a bad IDM is refused");
        assert_eq!(bad.key, "match_idm.lambda");
    }

    #[test]
    fn zero_capacity_is_a_config_error() {
        let err = FifoConfig { capacity: 0, match_idm: None }
            .build(&BuildContext { seed: 0, feature_channels: 1 })
            .err()
            .expect("capacity 0 must be refused");
        assert_eq!(err.key, "capacity");
    }
}

//! WVN's unbounded memory: every node at least `min_spacing_m` of travel from the
//! previous kept one, all kept, sampled uniformly (the paper's WVN baseline).

use imost_core::config::{BuildContext, MemoryConfig};
use imost_core::error::require_positive;
use imost_core::{ConfigError, ImageNode, Memory, MemoryEvent};

/// `kind = "wvn_unbounded"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WvnUnboundedConfig {
    /// Travel between kept nodes, metres. Default 0.2, WVN's supervision-graph spacing.
    pub min_spacing_m: f64,
}

impl Default for WvnUnboundedConfig {
    fn default() -> Self {
        Self { min_spacing_m: 0.2 }
    }
}

#[imost_core::plugin(
    "wvn_unbounded",
    "every node ≥ min_spacing_m of travel apart, never evicted, uniform sampling (WVN)"
)]
impl MemoryConfig for WvnUnboundedConfig {
    fn build(&self, _: &BuildContext) -> Result<Box<dyn Memory>, ConfigError> {
        require_positive("min_spacing_m", self.min_spacing_m)?;
        Ok(Box::new(WvnUnbounded::new(self.min_spacing_m)))
    }
}

/// Keeps every node spaced far enough along the path; one cluster (id 0).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct WvnUnbounded {
    min_spacing_m: f64,
    nodes: Vec<ImageNode>,
}

impl WvnUnbounded {
    pub fn new(min_spacing_m: f64) -> Self {
        Self { min_spacing_m, nodes: Vec::new() }
    }
}

impl Memory for WvnUnbounded {
    fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent> {
        if let Some(last) = self.nodes.last() {
            let spacing = node.travel_m - last.travel_m;
            if spacing < self.min_spacing_m {
                return vec![MemoryEvent::Dropped {
                    node: node.id,
                    reason: format!("{spacing:.3} m from node {}, below {} m", last.id, self.min_spacing_m),
                }];
            }
        }
        let event = MemoryEvent::Joined { node: node.id, cluster: 0, distance: None };
        self.nodes.push(node);
        vec![event]
    }

    crate::uniform_single_cluster!(nodes);

    fn save(&self, path: &std::path::Path) -> imost_core::Result<()> {
        crate::save_state(path, "wvn_unbounded", self)
    }

    fn load(&mut self, path: &std::path::Path) -> imost_core::Result<()> {
        let loaded: Self = crate::load_state(path, "wvn_unbounded")?;
        if loaded.min_spacing_m != self.min_spacing_m {
            return Err(imost_core::Error::parse(
                path,
                None,
                Some("min_spacing_m"),
                format!("the saved memory has min_spacing_m {}, this one {}", loaded.min_spacing_m, self.min_spacing_m),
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

    #[test]
    fn drops_nodes_closer_than_the_spacing_and_keeps_the_rest() {
        let mut memory = WvnUnbounded::new(0.2);
        let travels = [0.0, 0.1, 0.25, 0.3, 0.5, 10.0];
        let kept: Vec<bool> = travels
            .iter()
            .enumerate()
            .map(|(id, &t)| matches!(memory.insert(node(id as u64, t))[..], [MemoryEvent::Joined { .. }]))
            .collect();
        // 0.1 is 0.1 from 0.0; 0.3 is 0.05 from 0.25; 0.5 is 0.25 from 0.25.
        assert_eq!(kept, vec![true, false, true, false, true, true]);
        assert_eq!(memory.clusters()[0].nodes, vec![0, 2, 4, 5]);
        assert!(memory.memory_bytes() > 0);
    }
}

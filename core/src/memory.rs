//! The `Memory` contract: where image nodes live between the stream and the learner.

use std::path::Path;

use rand::RngCore;

use crate::error::Result;
use crate::node::{ImageNode, NodeId};

/// What one insert did, so every decision of a memory can be logged and explained.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum MemoryEvent {
    /// The node started a new cluster.
    NewCluster { node: NodeId, cluster: usize },
    /// The node joined an existing cluster, at `distance` from its centre where the policy
    /// measures one.
    Joined { node: NodeId, cluster: usize, distance: Option<f64> },
    /// A stored node was removed to make room.
    Evicted { node: NodeId, cluster: usize },
    /// The node was not stored.
    Dropped { node: NodeId, reason: String },
    /// Cluster `from` was merged into cluster `into` (its id is retired).
    Merged { from: usize, into: usize, distance: f64 },
}

/// One cluster of a memory, as shown in the cluster table.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClusterSummary {
    pub id: usize,
    /// Node ids stored in the cluster, oldest first.
    pub nodes: Vec<NodeId>,
    /// How many of the nodes carry each scene label of the walk (for reports only).
    pub scenes: std::collections::BTreeMap<String, usize>,
}

impl ClusterSummary {
    /// Builds a summary from the nodes of one cluster.
    pub fn of<'a>(id: usize, nodes: impl IntoIterator<Item = &'a ImageNode>) -> Self {
        let mut summary = Self { id, nodes: Vec::new(), scenes: Default::default() };
        for node in nodes {
            summary.nodes.push(node.id);
            *summary.scenes.entry(node.scene.clone()).or_default() += 1;
        }
        summary
    }
}

/// A replay memory of image nodes (paper Sec. III-C), with its sampling policy.
///
/// ## Design
/// `insert` returns events instead of logging so the caller decides what to show;
/// `sample` takes the RNG so every draw is seeded from the config; losses flow back
/// through `report_losses` so uncertainty-aware policies need nothing else from the
/// learner. A memory must not look at `ImageNode::scene`: the stream has no scene ids.
///
/// ## Example
/// ```
/// use imost_core::{ClusterSummary, ImageNode, Memory, MemoryEvent, NodeId};
/// use rand::RngCore;
///
/// /// Keeps only the newest node.
/// #[derive(Default)]
/// struct Newest(Option<ImageNode>);
/// impl Memory for Newest {
///     fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent> {
///         let mut events = Vec::new();
///         if let Some(old) = self.0.take() {
///             events.push(MemoryEvent::Evicted { node: old.id, cluster: 0 });
///         }
///         events.push(MemoryEvent::Joined { node: node.id, cluster: 0, distance: None });
///         self.0 = Some(node);
///         events
///     }
///     fn sample(&self, count: usize, _: &mut dyn RngCore) -> Vec<&ImageNode> {
///         self.0.iter().cycle().take(if self.0.is_some() { count } else { 0 }).collect()
///     }
///     fn report_losses(&mut self, _: &[(NodeId, f32)]) {}
///     fn len(&self) -> usize { self.0.iter().count() }
///     fn clusters(&self) -> Vec<ClusterSummary> { vec![ClusterSummary::of(0, self.0.iter())] }
///     fn memory_bytes(&self) -> usize { self.0.as_ref().map_or(0, ImageNode::bytes) }
///     fn sampling_distribution(&self) -> Vec<(NodeId, f64)> { self.0.iter().map(|n| (n.id, 1.0)).collect() }
///     fn save(&self, _: &std::path::Path) -> imost_core::Result<()> { Ok(()) }
///     fn load(&mut self, _: &std::path::Path) -> imost_core::Result<()> { Ok(()) }
/// }
/// let memory = Newest::default();
/// assert_eq!(memory.len(), 0);
/// ```
pub trait Memory: Send {
    /// Offers a node to the memory and reports what happened to it and to others.
    fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent>;

    /// Draws `count` nodes with replacement by the memory's sampling policy; empty when
    /// the memory is empty.
    fn sample(&self, count: usize, rng: &mut dyn RngCore) -> Vec<&ImageNode>;

    /// Per-node reconstruction losses from the learner's last step on them.
    fn report_losses(&mut self, losses: &[(NodeId, f32)]);

    /// Number of nodes stored.
    fn len(&self) -> usize;

    /// Whether no node is stored.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The clusters and their nodes, by cluster id.
    fn clusters(&self) -> Vec<ClusterSummary>;

    /// Bytes held by the stored nodes and the policy's own state.
    fn memory_bytes(&self) -> usize;

    /// The probability with which one draw of [`sample`](Memory::sample) returns each
    /// stored node, by node id; it sums to 1 (empty when the memory is). The
    /// conformance suite checks `sample` against it.
    fn sampling_distribution(&self) -> Vec<(NodeId, f64)>;

    /// Writes the memory's whole state (nodes, clusters, losses) to `path`.
    fn save(&self, path: &Path) -> Result<()>;

    /// Restores a state written by [`save`](Memory::save) of the same kind of memory;
    /// afterwards the memory behaves exactly as the saved one did.
    fn load(&mut self, path: &Path) -> Result<()>;
}

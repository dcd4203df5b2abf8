//! The conformance suite every [`Memory`] must pass, written once and run over each
//! implementation (here and in extension crates such as `memories/reservoir`).
//!
//! Call [`check_all`] from a test with a factory for the memory under test.

use std::collections::BTreeSet;

use imost_core::init::rng_for;
use imost_core::node::{NodeStats, PixelSamples};
use imost_core::{ImageNode, Label, Memory, MemoryEvent, NodeId, Pose};
use rand::Rng;

/// Builds a fresh memory of the kind under test.
pub type Factory<'a> = &'a dyn Fn() -> Box<dyn Memory>;

/// What the suite may assume about a memory.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Most nodes a cluster may hold, if bounded.
    pub per_cluster: Option<usize>,
    /// Most nodes the memory may hold, if bounded.
    pub total: Option<usize>,
}

/// A node with `pixels` traversable pixels drawn around `mean` (σ `std`), 0.3 m of travel
/// per id so spacing-based memories keep it.
pub fn synthetic_node(id: NodeId, mean: &[f32], std: f32, pixels: usize) -> ImageNode {
    let channels = mean.len();
    let mut rng = rng_for(id, "conformance.node");
    let mut features = Vec::with_capacity(pixels * channels);
    for _ in 0..pixels {
        for &m in mean {
            features.push(m + std * (rng.random_range(-1.0f32..1.0) * 1.732));
        }
    }
    let samples = PixelSamples::new(channels, features, vec![Label::Traversable; pixels]).expect("consistent sizes");
    ImageNode {
        id,
        scene: format!("g{}", mean.first().map_or(0, |m| m.round() as i64)),
        world_from_base: Pose::translation(0.3 * id as f64, 0.0, 0.45),
        travel_m: 0.3 * id as f64,
        stats: NodeStats { mean: mean.to_vec(), std: vec![std; channels], pixel_count: pixels },
        samples,
    }
}

/// A stream of nodes from three well-separated groups, in blocks.
pub fn grouped_stream(count: usize) -> Vec<ImageNode> {
    (0..count as u64)
        .map(|id| {
            let group = (id as usize * 3 / count.max(1)) as f32;
            let wobble = ((id * 7919) % 13) as f32 / 130.0;
            synthetic_node(id, &[4.0 * group + wobble, -2.0 * group, 1.0], 0.3, 16)
        })
        .collect()
}

/// Runs every check; panics with a message naming the failed one.
pub fn check_all(make: Factory<'_>, limits: Limits) {
    capacity_is_never_exceeded(make, limits);
    events_account_for_every_node(make);
    sampling_follows_the_declared_distribution(make);
    save_and_load_round_trip(make);
    empty_and_single_pixel_nodes_are_handled(make);
}

/// No cluster and no memory ever holds more than its bound.
pub fn capacity_is_never_exceeded(make: Factory<'_>, limits: Limits) {
    let mut memory = make();
    for node in grouped_stream(400) {
        memory.insert(node);
        if let Some(total) = limits.total {
            assert!(memory.len() <= total, "capacity: {} nodes held, bound {total}", memory.len());
        }
        if let Some(per_cluster) = limits.per_cluster {
            for cluster in memory.clusters() {
                assert!(
                    cluster.nodes.len() <= per_cluster,
                    "capacity: cluster {} holds {}",
                    cluster.id,
                    cluster.nodes.len()
                );
            }
        }
        let listed: usize = memory.clusters().iter().map(|c| c.nodes.len()).sum();
        assert_eq!(listed, memory.len(), "capacity: clusters list {listed} nodes, len() says {}", memory.len());
    }
}

/// The stored set changes only as the events say: stored on new-cluster or joined,
/// removed on evicted, never stored on dropped; no node appears twice.
pub fn events_account_for_every_node(make: Factory<'_>) {
    let mut memory = make();
    let mut expected: BTreeSet<NodeId> = BTreeSet::new();
    for node in grouped_stream(300) {
        let id = node.id;
        let events = memory.insert(node);
        assert!(!events.is_empty(), "events: inserting node {id} reported nothing");
        for event in events {
            match event {
                MemoryEvent::NewCluster { node, .. } | MemoryEvent::Joined { node, .. } => {
                    assert!(expected.insert(node), "events: node {node} stored twice");
                }
                MemoryEvent::Evicted { node, .. } => {
                    assert!(expected.remove(&node), "events: evicted node {node} was not stored")
                }
                MemoryEvent::Dropped { node, .. } => {
                    assert_eq!(node, id, "events: dropped a node other than the one offered")
                }
                MemoryEvent::Merged { .. } => {}
            }
        }
        let mut stored = Vec::new();
        for cluster in memory.clusters() {
            stored.extend(cluster.nodes);
        }
        let unique: BTreeSet<NodeId> = stored.iter().copied().collect();
        assert_eq!(unique.len(), stored.len(), "events: a node is held twice");
        assert_eq!(unique, expected, "events: stored nodes differ from what the events said after node {id}");
    }
}

/// Draws match [`Memory::sampling_distribution`]: a chi-square test over 40 000 seeded
/// draws, passing while the statistic stays below df + 5·√(2·df) (about five standard
/// deviations above its mean), after losses have been reported.
pub fn sampling_follows_the_declared_distribution(make: Factory<'_>) {
    let mut memory = make();
    for node in grouped_stream(90) {
        memory.insert(node);
    }
    let mut rng = rng_for(1, "conformance.losses");
    let losses: Vec<(NodeId, f32)> =
        memory.clusters().iter().flat_map(|c| c.nodes.clone()).map(|id| (id, rng.random_range(0.01f32..1.0))).collect();
    memory.report_losses(&losses[..losses.len() / 2]);
    let distribution = memory.sampling_distribution();
    let total: f64 = distribution.iter().map(|(_, p)| p).sum();
    assert!((total - 1.0).abs() < 1e-9, "sampling: declared probabilities sum to {total}");
    let draws = 40_000;
    let mut rng = rng_for(2, "conformance.draws");
    let sample = memory.sample(draws, &mut rng);
    assert_eq!(sample.len(), draws, "sampling: asked {draws}, got {}", sample.len());
    let mut counts = std::collections::BTreeMap::<NodeId, usize>::new();
    for node in sample {
        *counts.entry(node.id).or_default() += 1;
    }
    let mut chi2 = 0.0;
    for &(id, p) in &distribution {
        let expected = p * draws as f64;
        let observed = counts.remove(&id).unwrap_or(0) as f64;
        chi2 += (observed - expected).powi(2) / expected.max(1e-12);
    }
    assert!(counts.is_empty(), "sampling: drew nodes outside the distribution: {counts:?}");
    let df = (distribution.len() as f64 - 1.0).max(1.0);
    let bound = df + 5.0 * (2.0 * df).sqrt();
    assert!(chi2 < bound, "sampling: chi-square {chi2:.1} over {df} degrees of freedom, bound {bound:.1}");
    assert!(make().sample(5, &mut rng).is_empty(), "sampling: an empty memory returned nodes");
}

/// A memory saved and loaded into a fresh one behaves identically afterwards.
pub fn save_and_load_round_trip(make: Factory<'_>) {
    let dir = std::env::temp_dir().join(format!(
        "imost-conformance-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("memory.json");
    let stream = grouped_stream(120);
    let mut original = make();
    for node in stream[..80].iter().cloned() {
        original.insert(node);
    }
    original.report_losses(&[(stream[70].id, 0.5), (stream[75].id, 0.01)]);
    original.save(&path).expect("save");
    let mut restored = make();
    restored.load(&path).expect("load");
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(restored.clusters(), original.clusters(), "round trip: clusters differ after load");
    assert_eq!(restored.sampling_distribution(), original.sampling_distribution(), "round trip: distributions differ");
    for node in stream[80..].iter().cloned() {
        assert_eq!(restored.insert(node.clone()), original.insert(node), "round trip: inserts diverge");
    }
    let ids = |memory: &dyn Memory| -> Vec<NodeId> {
        memory.sample(50, &mut rng_for(9, "conformance.rt")).iter().map(|n| n.id).collect()
    };
    assert_eq!(ids(restored.as_ref()), ids(original.as_ref()), "round trip: samples diverge");
    let bogus = std::env::temp_dir().join(format!("imost-conformance-bogus-{}", std::process::id()));
    std::fs::write(&bogus, b"{\"kind\": \"no-such-memory\", \"version\": 1, \"state\": {}}").expect("write");
    assert!(make().load(&bogus).is_err(), "round trip: a state of another kind was accepted");
    let _ = std::fs::remove_file(&bogus);
}

/// Nodes with no traversable pixel and with a single one neither panic nor corrupt it.
pub fn empty_and_single_pixel_nodes_are_handled(make: Factory<'_>) {
    let mut memory = make();
    let mut empty = synthetic_node(0, &[1.0, 2.0], 0.0, 0);
    empty.stats = NodeStats { mean: vec![0.0, 0.0], std: vec![0.0, 0.0], pixel_count: 0 };
    let events = memory.insert(empty);
    assert!(!events.is_empty(), "edge nodes: inserting an empty node reported nothing");
    memory.insert(synthetic_node(1, &[1.0, 2.0], 0.0, 1));
    memory.insert(synthetic_node(2, &[1.0, 2.0], 0.0, 1));
    let mut rng = rng_for(3, "conformance.edge");
    for node in memory.sample(10, &mut rng) {
        assert!(node.id <= 2);
    }
    let total: f64 = memory.sampling_distribution().iter().map(|(_, p)| p).sum();
    assert!(memory.is_empty() || (total - 1.0).abs() < 1e-9, "edge nodes: distribution sums to {total}");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Fifo, Idm, IdmConfig, WvnUnbounded};

    #[test]
    fn fifo_conforms() {
        check_all(&|| Box::new(Fifo::new(25)), Limits { per_cluster: Some(25), total: Some(25) });
    }

    #[test]
    fn fifo_matching_a_bounded_idm_conforms() {
        let config = IdmConfig { capacity: 6, max_clusters: Some(2), lambda: 0.05, ..Default::default() };
        check_all(&|| Box::new(Fifo::matching(config.clone())), Limits { per_cluster: Some(12), total: Some(12) });
    }

    #[test]
    fn wvn_unbounded_conforms() {
        check_all(&|| Box::new(WvnUnbounded::new(0.2)), Limits { per_cluster: None, total: None });
    }

    #[test]
    fn idm_conforms() {
        check_all(
            &|| Box::new(Idm::new(IdmConfig { capacity: 10, ..Default::default() })),
            Limits { per_cluster: Some(10), total: None },
        );
    }

    #[test]
    fn bounded_idm_conforms() {
        let config = IdmConfig { capacity: 6, max_clusters: Some(2), lambda: 0.05, ..Default::default() };
        check_all(&|| Box::new(Idm::new(config.clone())), Limits { per_cluster: Some(6), total: Some(12) });
    }
}

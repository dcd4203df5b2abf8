//! The reservoir memory passes the suite every memory must pass.

use imost_core::Memory;
use imost_core::config::{BuildContext, MemoryConfig};
use imost_memories::conformance::{Limits, check_all};
use imost_memory_reservoir::ReservoirConfig;

fn build(capacity: usize) -> Box<dyn Memory> {
    ReservoirConfig { capacity }.build(&BuildContext { seed: 3, feature_channels: 3 }).expect("valid config")
}

#[test]
fn reservoir_conforms() {
    check_all(&|| build(30), Limits { per_cluster: Some(30), total: Some(30) });
}

#[test]
fn every_node_of_the_stream_is_kept_with_equal_chance() {
    // Over many seeds, early and late nodes of a 100-node stream are kept ~30 % each.
    let mut kept = [0usize; 100];
    for seed in 0..300 {
        let mut memory =
            ReservoirConfig { capacity: 30 }.build(&BuildContext { seed, feature_channels: 3 }).expect("valid");
        for node in imost_memories::conformance::grouped_stream(100) {
            memory.insert(node);
        }
        for id in memory.clusters()[0].nodes.clone() {
            kept[id as usize] += 1;
        }
    }
    let (early, late): (usize, usize) = (kept[..20].iter().sum(), kept[80..].iter().sum());
    // Each expects 20 · 300 · 0.3 = 1800; ±200 is beyond five standard deviations.
    assert!(early.abs_diff(1800) < 200 && late.abs_diff(1800) < 200, "early {early}, late {late}");
}

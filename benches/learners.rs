//! Learner speed per backend: one train step of 4096 pixels (8 nodes × 512) and
//! whole-image inference (prediction + reconstruction error) on a 224×224 map, for
//! d = 32, 90 and 384 channels, with every backend of this build side by side and the
//! ratio to candle measured in the same run.
//!
//! `cargo xtask bench learners [--backends candle,burn,tch]` (which builds this with the
//! right features), or `cargo bench -p imost --bench learners --features burn`.

#[path = "common/timing.rs"]
mod timing;

use imost::core::config::{BuildContext, LearnerConfig};
use imost::core::init::rng_for;
use imost::core::node::{NodeStats, PixelSamples};
use imost::core::{FeatureMap, ImageNode, Label, Learner, Pose};
use imost::learners::{BackendName, ImostVaeConfig, WvnMlpConfig, linked_backends};
use rand::Rng;
use timing::median;

const PIXELS_PER_NODE: usize = 512;
const NODES: usize = 8;
const SIDE: usize = 224;

fn node(id: u64, d: usize) -> ImageNode {
    let mut rng = rng_for(id, "bench.node");
    let rows = 1024;
    let features = (0..rows * d).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let labels = (0..rows)
        .map(|i| match i % 3 {
            0 => Label::Traversable,
            1 => Label::NotTraversable,
            _ => Label::Unknown,
        })
        .collect();
    ImageNode {
        id,
        scene: "bench".into(),
        world_from_base: Pose::identity(),
        travel_m: 0.0,
        stats: NodeStats { mean: vec![0.0; d], std: vec![0.5; d], pixel_count: rows },
        samples: PixelSamples::new(d, features, labels).expect("rows × d"),
    }
}

fn config(learner: &str, backend: BackendName) -> Box<dyn LearnerConfig> {
    match learner {
        "wvn_mlp" => Box::new(WvnMlpConfig { backend, pixels_per_node: PIXELS_PER_NODE, ..Default::default() }),
        _ => Box::new(ImostVaeConfig { backend, pixels_per_node: PIXELS_PER_NODE, ..Default::default() }),
    }
}

fn main() {
    let backends = linked_backends();
    println!(
        "learner step ({NODES} nodes × {PIXELS_PER_NODE} px = {} px) and {SIDE}×{SIDE} inference, median ms; \
         ratio = backend / candle in this run; {} threads available",
        NODES * PIXELS_PER_NODE,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!(
        "{:<10} {:>4} {:<7} {:>9} {:>7} {:>10} {:>7}",
        "learner", "d", "backend", "step ms", "ratio", "infer ms", "ratio"
    );
    for learner in ["wvn_mlp", "imost_vae"] {
        for d in [32usize, 90, 384] {
            let nodes: Vec<ImageNode> = (0..NODES as u64).map(|id| node(id, d)).collect();
            let batch: Vec<&ImageNode> = nodes.iter().collect();
            let mut rng = rng_for(0, "bench.map");
            let map =
                FeatureMap::new(d, SIDE, SIDE, (0..d * SIDE * SIDE).map(|_| rng.random_range(-1.0f32..1.0)).collect())
                    .expect("d × 224 × 224");
            let mut reference: Option<(f64, f64)> = None;
            let mut timings = Vec::new();
            for backend in &backends {
                let context = BuildContext { seed: 0, feature_channels: d };
                let mut model: Box<dyn Learner> =
                    config(learner, backend.clone()).build(&context).expect("the bench's configs are valid");
                let mut step_rng = rng_for(0, "bench.steps");
                let step = median(3, 15, || {
                    model.train_step(&batch, &mut step_rng).expect("a step on valid data");
                });
                let infer = median(1, 5, || {
                    model.predict(&map).expect("inference on a valid map");
                });
                timings.push((backend.as_str().to_owned(), step, infer));
                let (step_ref, infer_ref) = *reference.get_or_insert((step, infer));
                println!(
                    "{learner:<10} {d:>4} {:<7} {:>9.2} {:>7.2} {:>10.2} {:>7.2}",
                    backend.as_str(),
                    step * 1e3,
                    step / step_ref,
                    infer * 1e3,
                    infer / infer_ref
                );
            }
            // Issue 20's kernel target, native against libtorch on the same network.
            let timing = |name: &str| timings.iter().find(|(b, ..)| b == name).map(|&(_, step, infer)| (step, infer));
            if let (Some(native), Some(tch)) = (timing("native"), timing("tch")) {
                println!(
                    "{learner:<10} {d:>4} native / tch: step {:.2}, inference {:.2}",
                    native.0 / tch.0,
                    native.1 / tch.1
                );
            }
        }
    }
}

//! Toy data for learner tests: small nodes with a learnable traversable/other split.

use imost_core::init::rng_for;
use imost_core::node::{NodeStats, PixelSamples};
use imost_core::{FeatureMap, ImageNode, Label, Pose};
use rand::Rng;

/// A node of `d` channels and 200 pixels: traversable pixels near one prototype,
/// the others (half labelled not traversable, half unknown) near another, jittered.
pub fn toy_node(id: u64, d: usize) -> ImageNode {
    let mut rng = rng_for(id, "toy");
    let mut features = Vec::new();
    let mut labels = Vec::new();
    for i in 0..200 {
        let traversable = i % 2 == 0;
        for c in 0..d {
            let centre = if (c % 2 == 0) == traversable { 1.0 } else { 0.0 };
            features.push(centre + rng.random_range(-0.1f32..0.1));
        }
        labels.push(match (traversable, i % 4) {
            (true, _) => Label::Traversable,
            (false, 1) => Label::NotTraversable,
            _ => Label::Unknown,
        });
    }
    let mean = (0..d).map(|c| if c % 2 == 0 { 1.0 } else { 0.0 }).collect();
    ImageNode {
        id,
        scene: "toy".into(),
        world_from_base: Pose::identity(),
        travel_m: 0.0,
        stats: NodeStats { mean, std: vec![0.05; d], pixel_count: 100 },
        samples: PixelSamples::new(d, features, labels).expect("200 rows of d"),
    }
}

/// Two pixels of `d` channels: pixel 0 the traversable prototype, pixel 1 the other.
pub fn two_pixel_map(d: usize) -> FeatureMap {
    let data = (0..d)
        .flat_map(|c| {
            let traversable = if c % 2 == 0 { 1.0 } else { 0.0 };
            [traversable, 1.0 - traversable]
        })
        .collect();
    FeatureMap::new(d, 1, 2, data).expect("d×1×2")
}

/// A `d`-channel map of `h`×`w` pixels with values in [−1, 2), for comparing predictions.
pub fn probe_map(d: usize, h: usize, w: usize, seed: u64) -> FeatureMap {
    let mut rng = rng_for(seed, "probe");
    FeatureMap::new(d, h, w, (0..d * h * w).map(|_| rng.random_range(-1.0f32..2.0)).collect()).expect("d×h×w")
}

//! The ground context (`online.ground_context`, docs/experiments/038): a learner that sees
//! only a pixel's features cannot call one surface ground in one scene and not in another
//! (grass beside a lawn's path, grass beside a forest's trail, ledger 034). With the
//! context each memory node's samples carry the node's own V mean, the look of the ground
//! its frame was annotated on, and an image is predicted with the V of the node whose
//! frame looks most like it. The choice reads the image's mean features, not its
//! prediction, so it needs no first pass.

use imost_core::{FeatureMap, ImageNode, Label};

/// Memory nodes as the context reads them, drawn once per evaluation.
#[derive(Debug, Default)]
pub struct GroundContext {
    entries: Vec<Entry>,
}

#[derive(Debug)]
struct Entry {
    /// The node's V mean: the mean features of its traversable pixels.
    ground: Vec<f32>,
    /// The mean features of its not-traversable samples (the ground's where it has none).
    elsewhere: Vec<f32>,
    /// How many pixels of its frame its mask called traversable.
    traversable_pixels: usize,
}

impl GroundContext {
    /// The context of these nodes (those with no traversable pixel left out), drawn from
    /// the memory with [`crate::decision::distinct_nodes`].
    pub(crate) fn of<'a>(nodes: impl IntoIterator<Item = &'a ImageNode>) -> Self {
        Self { entries: nodes.into_iter().filter(|n| n.stats.pixel_count > 0).map(Entry::of).collect() }
    }

    /// `features` with the context of the node whose frame looks most like them: its
    /// ground's mean features appended as constant channels (zeros when the memory held
    /// none). A node's frame is summed up as its ground and elsewhere means weighted by
    /// its traversable share, the image by its mean features; every frame of a walk has
    /// the image's size.
    pub fn apply(&self, features: &FeatureMap) -> FeatureMap {
        let means = features.channel_means();
        let pixels = features.pixel_count().max(1) as f32;
        let distance = |entry: &Entry| {
            let share = (entry.traversable_pixels as f32 / pixels).min(1.0);
            entry
                .ground
                .iter()
                .zip(&entry.elsewhere)
                .zip(&means)
                .map(|((g, e), m)| (share * g + (1.0 - share) * e - m).powi(2))
                .sum::<f32>()
        };
        let nearest = self.entries.iter().min_by(|a, b| distance(a).total_cmp(&distance(b)));
        match nearest {
            Some(entry) if entry.ground.len() == features.channels() => features.with_constant_channels(&entry.ground),
            _ => features.with_constant_channels(&vec![0.0; features.channels()]),
        }
    }
}

impl Entry {
    fn of(node: &ImageNode) -> Self {
        let ground = node.stats.mean.clone();
        let channels = node.samples.channels();
        let own = ground.len().min(channels);
        let mut sum = vec![0.0f64; own];
        let mut count = 0usize;
        for (row, label) in node.samples.features().chunks_exact(channels.max(1)).zip(node.samples.labels()) {
            if *label == Label::NotTraversable {
                for (s, &v) in sum.iter_mut().zip(&row[..own]) {
                    *s += f64::from(v);
                }
                count += 1;
            }
        }
        let elsewhere =
            if count == 0 { ground.clone() } else { sum.iter().map(|s| (s / count as f64) as f32).collect() };
        Self { ground, elsewhere, traversable_pixels: node.stats.pixel_count }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::{NodeStats, PixelSamples, Pose};

    /// A node of one channel whose ground reads `ground` and the rest `elsewhere`, its
    /// mask calling `share` of a 10-pixel frame traversable.
    fn node(id: u64, ground: f32, elsewhere: f32, share: usize) -> ImageNode {
        let samples =
            PixelSamples::new(2, vec![ground, ground, elsewhere, 0.0], vec![Label::Traversable, Label::NotTraversable])
                .unwrap();
        ImageNode {
            id,
            scene: format!("scene {id}"),
            world_from_base: Pose::translation(0.0, 0.0, 0.45),
            travel_m: 0.0,
            stats: NodeStats { mean: vec![ground], std: vec![0.1], pixel_count: share },
            samples,
        }
    }

    #[test]
    fn an_image_takes_the_ground_of_the_node_whose_frame_looks_like_it() {
        // A brown trail in grass (frame mean 0.5 × 0.2 + 0.5 × 0.8 = 0.5) and a lawn all
        // grass (0.9 × 0.8 + 0.1 × 0.1 = 0.73).
        let (trail, lawn) = (node(1, 0.2, 0.8, 5), node(2, 0.8, 0.1, 9));
        let context = GroundContext::of([&trail, &lawn]);
        let image = |value: f32| FeatureMap::new(1, 2, 5, vec![value; 10]).unwrap();
        for (mean, ground) in [(0.5, 0.2), (0.75, 0.8)] {
            let with = context.apply(&image(mean));
            assert_eq!(with.channels(), 2);
            assert_eq!(with.channel(0), image(mean).channel(0), "the features themselves are kept");
            assert!(with.channel(1).iter().all(|&v| v == ground), "mean {mean}: {:?}", with.channel(1));
        }
        // An empty memory gives a context of zeros; so does a node of another width.
        let none = GroundContext::of([]);
        assert!(none.apply(&image(0.5)).channel(1).iter().all(|&v| v == 0.0));
        let wide = FeatureMap::new(2, 1, 2, vec![0.5; 4]).unwrap();
        assert_eq!(context.apply(&wide).channels(), 4);
        assert!(context.apply(&wide).channel(3).iter().all(|&v| v == 0.0));
    }
}

//! `knn`: per-image k-means on the dense features, the labeler of WVN's feature mode and
//! the paper's "w/o SAM" ablation (Sec. IV, Table II). A cluster is traversable when a
//! projected foot centre falls in it.
//!
//! Spherical k-means (cosine similarity on unit-length feature vectors): k-means++
//! seeding and Lloyd iterations on a seeded sample of pixels, then every pixel joins
//! its most similar centre. The seed comes from the config, and each frame starts from
//! the same RNG state, so a frame's clusters never depend on the frames before it.

use rand::Rng;

use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::init::rng_for;
use imost_core::{Annotator, ConfigError, Error, FeatureMap, FootprintPrompts, Label, Mask, Result, RgbImage};

use crate::prompt::{Outside, has_positive, pixel_of, prompt_points};

/// `kind = "knn"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KnnConfig {
    /// k, clusters per image. Default 20 (WVN).
    pub clusters: usize,
    /// Lloyd iterations. Default 10.
    pub iterations: usize,
    /// Pixels the clusters are fitted on (all pixels are then assigned). Default 4096.
    pub sample_pixels: usize,
    /// Positive prompts taken evenly from the footprint swath beside the foot centres.
    /// Default 32 (IoU 0.54 on the five-scene walk at 224×224; foot centres alone, 0.12).
    pub swath_prompts: usize,
    /// Clusters no footprint falls in: `unknown` (default) or `not_traversable`.
    pub outside: Outside,
}

impl Default for KnnConfig {
    fn default() -> Self {
        Self { clusters: 20, iterations: 10, sample_pixels: 4096, swath_prompts: 32, outside: Outside::Unknown }
    }
}

#[imost_core::plugin(
    "knn",
    "per-image cosine k-means on the features (WVN, the paper's w/o SAM): clusters under a footprint"
)]
impl AnnotatorConfig for KnnConfig {
    fn build(&self, context: &BuildContext) -> std::result::Result<Box<dyn Annotator>, ConfigError> {
        imost_core::error::require_at_least("clusters", self.clusters, 1)?;
        imost_core::error::require_at_least("iterations", self.iterations, 1)?;
        imost_core::error::require_at_least("sample_pixels", self.sample_pixels, self.clusters)?;
        Ok(Box::new(Knn { config: self.clone(), seed: context.seed }))
    }
}

/// The KNN annotator.
#[derive(Debug, Clone)]
pub struct Knn {
    config: KnnConfig,
    seed: u64,
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn normalise(v: &mut [f32]) {
    let norm = dot(v, v).sqrt();
    if norm > 0.0 {
        v.iter_mut().for_each(|x| *x /= norm);
    }
}

impl Knn {
    /// The cluster of every pixel of `features`.
    pub fn clusters(&self, features: &FeatureMap) -> Result<Vec<u32>> {
        features.check_finite()?;
        let (c, n) = (features.channels(), features.pixel_count());
        if n == 0 {
            return Err(Error::InvalidInput("k-means needs a non-empty feature map".into()));
        }
        let mut pixels = features.to_pixel_major();
        pixels.chunks_mut(c).for_each(normalise);
        let row = |i: usize| &pixels[i * c..(i + 1) * c];
        let mut rng = rng_for(self.seed, "annotator.knn");
        let sample: Vec<usize> = if n <= self.config.sample_pixels {
            (0..n).collect()
        } else {
            (0..self.config.sample_pixels).map(|_| rng.random_range(0..n)).collect()
        };
        let k = self.config.clusters.min(sample.len());
        // k-means++ with the cosine distance 1 − similarity.
        let mut centres: Vec<Vec<f32>> = vec![row(sample[rng.random_range(0..sample.len())]).to_vec()];
        let mut nearest: Vec<f32> = sample.iter().map(|&i| 1.0 - dot(row(i), &centres[0])).collect();
        while centres.len() < k {
            let total: f64 = nearest.iter().map(|&d| f64::from(d.max(0.0))).sum();
            let pick = if total > 0.0 {
                let mut target = rng.random::<f64>() * total;
                let mut pick = nearest.len() - 1;
                for (j, &d) in nearest.iter().enumerate() {
                    target -= f64::from(d.max(0.0));
                    if target <= 0.0 {
                        pick = j;
                        break;
                    }
                }
                pick
            } else {
                rng.random_range(0..sample.len())
            };
            let centre = row(sample[pick]).to_vec();
            for (d, &i) in nearest.iter_mut().zip(&sample) {
                *d = d.min(1.0 - dot(row(i), &centre));
            }
            centres.push(centre);
        }
        let assign = |i: usize, centres: &[Vec<f32>]| -> u32 {
            let v = row(i);
            let mut best = (0, f32::NEG_INFINITY);
            for (j, centre) in centres.iter().enumerate() {
                let s = dot(v, centre);
                if s > best.1 {
                    best = (j, s);
                }
            }
            best.0 as u32
        };
        for _ in 0..self.config.iterations {
            let mut sums = vec![vec![0.0f32; c]; k];
            let mut members = vec![0usize; k];
            for &i in &sample {
                let j = assign(i, &centres) as usize;
                members[j] += 1;
                sums[j].iter_mut().zip(row(i)).for_each(|(s, v)| *s += v);
            }
            // An emptied cluster keeps its centre.
            for ((centre, mut sum), count) in centres.iter_mut().zip(sums).zip(members) {
                if count > 0 {
                    normalise(&mut sum);
                    *centre = sum;
                }
            }
        }
        Ok((0..n).map(|i| assign(i, &centres)).collect())
    }
}

impl Annotator for Knn {
    fn annotate(&self, image: &RgbImage, features: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        features.check_size_of(image)?;
        if !has_positive(prompts) {
            return Ok(Mask::filled(w, h, Label::Unknown));
        }
        let clusters = self.clusters(features)?;
        let mut traversable = vec![false; self.config.clusters];
        let points = prompt_points(prompts, w, h, 0.0, self.config.swath_prompts);
        for pixel in points.iter().filter(|p| p.positive).filter_map(|p| pixel_of(p, w, h)) {
            traversable[clusters[pixel] as usize] = true;
        }
        let selected: Vec<bool> = clusters.iter().map(|&j| traversable[j as usize]).collect();
        self.config.outside.mask(w, h, &selected)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::footprint::PromptPoint;

    /// 2 channels over 20×10: the left half points one way, the right another, with
    /// magnitudes varying (cosine must ignore them).
    fn features() -> FeatureMap {
        let mut data = vec![0.0; 2 * 200];
        for y in 0..10 {
            for x in 0..20 {
                let scale = 1.0 + (x + y) as f32 * 0.3;
                let (a, b) = if x < 10 { (1.0, 0.1) } else { (0.1, 1.0) };
                data[y * 20 + x] = a * scale;
                data[200 + y * 20 + x] = b * scale;
            }
        }
        FeatureMap::new(2, 10, 20, data).unwrap()
    }

    fn knn(clusters: usize, seed: u64) -> Box<dyn Annotator> {
        KnnConfig { clusters, ..Default::default() }.build(&BuildContext { seed, feature_channels: 2 }).unwrap()
    }

    #[test]
    fn the_cluster_under_the_footprint_is_traversable() {
        let mut prompts = FootprintPrompts::empty(20, 10);
        prompts.points.push(PromptPoint { x: 3.5, y: 8.5, positive: true });
        let mask = knn(2, 0).annotate(&RgbImage::new(20, 10), &features(), &prompts).unwrap();
        for y in 0..10 {
            for x in 0..20 {
                let expected = if x < 10 { Label::Traversable } else { Label::Unknown };
                assert_eq!(mask.get(x, y), expected, "({x}, {y})");
            }
        }
    }

    #[test]
    fn clusters_are_seeded_by_the_config() {
        let run =
            |seed| Knn { config: KnnConfig { clusters: 5, ..Default::default() }, seed }.clusters(&features()).unwrap();
        assert_eq!(run(3), run(3));
        // Five clusters over two directions must split one side; where depends on the seed.
        assert!((0..20).any(|seed| run(seed) != run(0)), "the seed has no effect");
    }

    #[test]
    fn bad_input_and_settings_are_errors() {
        let ctx = BuildContext { seed: 0, feature_channels: 2 };
        assert_eq!(
            KnnConfig { clusters: 0, ..Default::default() }.build(&ctx).err().map(|e| e.key),
            Some("clusters".into())
        );
        let mut prompts = FootprintPrompts::empty(20, 10);
        prompts.points.push(PromptPoint { x: 1.0, y: 1.0, positive: true });
        assert!(knn(2, 0).annotate(&RgbImage::new(8, 8), &features(), &prompts).is_err());
        let mut bad = features();
        bad.channel_mut(0)[5] = f32::NAN;
        assert!(knn(2, 0).annotate(&RgbImage::new(20, 10), &bad, &prompts).is_err());
    }
}

//! Graph-based image segmentation (Felzenszwalb & Huttenlocher 2004): pixels are
//! nodes, 8-neighbour edges weighted by the distance between their feature vectors;
//! edges are taken in increasing weight and two components merge when the edge is no
//! heavier than either component's internal difference plus `scale / size`. Small
//! components are merged into a neighbour afterwards. The sorted edge list is shared,
//! so several scales cost one sort.

use imost_core::error::{require_at_least, require_non_negative};
use imost_core::{ConfigError, FeatureMap, Result, RgbImage};
use rayon::prelude::*;

/// Union-find with component sizes and internal differences.
struct Forest {
    parent: Vec<u32>,
    size: Vec<u32>,
    internal: Vec<f32>,
}

impl Forest {
    fn new(n: usize) -> Self {
        Self { parent: (0..n as u32).collect(), size: vec![1; n], internal: vec![0.0; n] }
    }

    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let grand = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = grand;
            x = grand;
        }
        x
    }

    fn union(&mut self, a: u32, b: u32, weight: f32) {
        let (big, small) = if self.size[a as usize] >= self.size[b as usize] { (a, b) } else { (b, a) };
        self.parent[small as usize] = big;
        self.size[big as usize] += self.size[small as usize];
        self.internal[big as usize] = weight;
    }
}

/// Pixel features, pixel-major: `channels` values per pixel.
#[derive(Debug, Clone)]
pub struct PixelFeatures<'a> {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub values: &'a [f32],
}

/// The 8-neighbour edges of an image (each pair once), sorted by weight.
pub fn sorted_edges(features: &PixelFeatures<'_>) -> Vec<(f32, u32, u32)> {
    let (w, h, c) = (features.width, features.height, features.channels);
    let at = |i: usize| &features.values[i * c..(i + 1) * c];
    let distance = |a: usize, b: usize| at(a).iter().zip(at(b)).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt();
    // Rows in parallel, concatenated in scan order: the same list as a serial scan.
    let rows: Vec<Vec<(f32, u32, u32)>> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut row = Vec::with_capacity(4 * w);
            for x in 0..w {
                let i = y * w + x;
                let mut push = |j: usize| row.push((distance(i, j), i as u32, j as u32));
                if x + 1 < w {
                    push(i + 1);
                }
                if y + 1 < h {
                    push(i + w);
                    if x + 1 < w {
                        push(i + w + 1);
                    }
                    if x > 0 {
                        push(i + w - 1);
                    }
                }
            }
            row
        })
        .collect();
    let mut edges = rows.concat();
    // A stable radix sort on the weight: ties keep their (deterministic) scan order.
    radsort::sort_by_key(&mut edges, |e| e.0);
    edges
}

/// One segmentation at `scale` (larger → larger segments), components under
/// `min_size` pixels merged away. Returns (label per pixel, number of labels).
pub fn segment(n: usize, edges: &[(f32, u32, u32)], scale: f32, min_size: usize) -> (Vec<u32>, usize) {
    let mut forest = Forest::new(n);
    for &(weight, a, b) in edges {
        let (ra, rb) = (forest.find(a), forest.find(b));
        if ra != rb {
            let limit_a = forest.internal[ra as usize] + scale / forest.size[ra as usize] as f32;
            let limit_b = forest.internal[rb as usize] + scale / forest.size[rb as usize] as f32;
            if weight <= limit_a.min(limit_b) {
                forest.union(ra, rb, weight);
            }
        }
    }
    for &(weight, a, b) in edges {
        let (ra, rb) = (forest.find(a), forest.find(b));
        if ra != rb && (forest.size[ra as usize] < min_size as u32 || forest.size[rb as usize] < min_size as u32) {
            forest.union(ra, rb, weight);
        }
    }
    let mut label_of_root = vec![u32::MAX; n];
    let mut labels = vec![0u32; n];
    let mut count = 0u32;
    for (pixel, label) in labels.iter_mut().enumerate() {
        let root = forest.find(pixel as u32) as usize;
        if label_of_root[root] == u32::MAX {
            label_of_root[root] = count;
            count += 1;
        }
        *label = label_of_root[root];
    }
    (labels, count as usize)
}

/// The per-pixel values segmentation compares: CIELAB (in units of 100, blurred by
/// `colour_sigma` pixels when positive, channel 0 the lightness) and, with
/// `feature_weight` > 0, the dense features beside it, each channel weighted by
/// `feature_weight`/√C so the features weigh `feature_weight` in all. Pixel-major.
pub fn colour_feature_values(
    image: &RgbImage,
    features: &FeatureMap,
    colour_sigma: f32,
    feature_weight: f32,
) -> Result<OwnedPixelFeatures> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    features.check_size_of(image)?;
    features.check_finite()?;
    let lab = imost_imaging::lab::rgb_to_lab(image);
    let planes: Vec<Vec<f32>> = lab
        .iter()
        .map(|plane| {
            let scaled: Vec<f32> = plane.iter().map(|v| v / 100.0).collect();
            if colour_sigma > 0.0 { imost_imaging::blur::gaussian(&scaled, w, h, colour_sigma) } else { scaled }
        })
        .collect();
    let feature_channels = if feature_weight > 0.0 { features.channels() } else { 0 };
    let channels = 3 + feature_channels;
    let feature_scale = feature_weight / (feature_channels.max(1) as f32).sqrt();
    let mut values = vec![0.0f32; w * h * channels];
    for pixel in 0..w * h {
        let row = &mut values[pixel * channels..(pixel + 1) * channels];
        for (c, plane) in planes.iter().enumerate() {
            row[c] = plane[pixel];
        }
        for c in 0..feature_channels {
            row[3 + c] = features.channel(c)[pixel] * feature_scale;
        }
    }
    Ok(OwnedPixelFeatures { width: w, height: h, channels, values })
}

/// [`PixelFeatures`] that own their values.
#[derive(Debug, Clone)]
pub struct OwnedPixelFeatures {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub values: Vec<f32>,
}

impl OwnedPixelFeatures {
    pub fn view(&self) -> PixelFeatures<'_> {
        PixelFeatures { width: self.width, height: self.height, channels: self.channels, values: &self.values }
    }
}

/// One segmentation: a label per pixel and the number of labels.
pub type Segmentation = (Vec<u32>, usize);

/// The settings of a multi-scale segmentation, as the configs that run one hold them.
#[derive(Debug, Clone, Copy)]
pub struct MultiScale<'a> {
    /// One segmentation per scale (k), over colour in units of 100 Lab.
    pub scales: &'a [f32],
    /// Segments smaller than this fraction of the image are merged into a neighbour.
    pub min_segment_fraction: f64,
    /// Weight of the dense features beside colour (see [`colour_feature_values`]).
    pub feature_weight: f32,
    /// Gaussian blur of the colour planes, pixels.
    pub colour_sigma: f32,
}

impl MultiScale<'_> {
    /// Checks every setting, naming the key at fault.
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        require_at_least("scales", self.scales.len(), 1)?;
        if let Some((i, s)) = self.scales.iter().enumerate().find(|(_, s)| !(s.is_finite() && **s > 0.0)) {
            return Err(ConfigError::invalid(format!("scales[{i}]"), format!("must be positive, found {s}")));
        }
        if !(self.min_segment_fraction.is_finite() && (0.0..=0.5).contains(&self.min_segment_fraction)) {
            return Err(ConfigError::invalid(
                "min_segment_fraction",
                format!("must be in [0, 0.5], found {}", self.min_segment_fraction),
            ));
        }
        require_non_negative("feature_weight", f64::from(self.feature_weight))?;
        require_non_negative("colour_sigma", f64::from(self.colour_sigma))?;
        Ok(())
    }

    /// One segmentation of `image` per scale, in scale order: (label per pixel, label
    /// count). The scales are independent passes over one sorted edge list, run in parallel.
    pub fn segment(&self, image: &RgbImage, features: &FeatureMap) -> Result<Vec<Segmentation>> {
        Ok(self.segment_with_values(image, features)?.1)
    }

    /// [`Self::segment`], with the per-pixel values it compared.
    pub fn segment_with_values(
        &self,
        image: &RgbImage,
        features: &FeatureMap,
    ) -> Result<(OwnedPixelFeatures, Vec<Segmentation>)> {
        let pixels = image.width() as usize * image.height() as usize;
        let values = colour_feature_values(image, features, self.colour_sigma, self.feature_weight)?;
        let edges = sorted_edges(&values.view());
        let min_size = ((pixels as f64 * self.min_segment_fraction).round() as usize).max(1);
        let segmentations = self.scales.par_iter().map(|&scale| segment(pixels, &edges, scale, min_size)).collect();
        Ok((values, segmentations))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 6×4 image: left half value 0, right half value 1, with faint noise.
    fn halves() -> Vec<f32> {
        (0..24).map(|i| if i % 6 < 3 { 0.01 * (i % 2) as f32 } else { 1.0 - 0.01 * (i % 3) as f32 }).collect()
    }

    #[test]
    fn two_regions_give_two_segments_and_a_huge_scale_gives_one() {
        let values = halves();
        let features = PixelFeatures { width: 6, height: 4, channels: 1, values: &values };
        let edges = sorted_edges(&features);
        assert_eq!(edges.len(), 5 * 4 + 6 * 3 + 2 * 5 * 3);
        let (labels, count) = segment(24, &edges, 0.5, 1);
        assert_eq!(count, 2);
        for (i, &label) in labels.iter().enumerate() {
            assert_eq!(label, if i % 6 < 3 { labels[0] } else { labels[3] }, "pixel {i}");
        }
        assert_eq!(segment(24, &edges, 1000.0, 1).1, 1);
        // Tiny components are merged into a neighbour.
        let (_, count) = segment(24, &edges, 0.0, 13);
        assert_eq!(count, 1);
    }
}

//! Graph-based image segmentation (Felzenszwalb & Huttenlocher 2004): pixels are
//! nodes, 8-neighbour edges weighted by the distance between their feature vectors;
//! edges are taken in increasing weight and two components merge when the edge is no
//! heavier than either component's internal difference plus `scale / size`. Small
//! components are merged into a neighbour afterwards. The sorted edge list is shared,
//! so several scales cost one sort.

use imost_core::error::{require_at_least, require_non_negative};
use imost_core::{ConfigError, Error, FeatureMap, Result, RgbImage};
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

/// The values segmentation compares, channel-major: each channel is a plane of
/// `width × height` values and the weight they are multiplied by before comparing.
/// Weighting on the fly keeps the dense features where they are: a pixel-major copy of
/// 22 channels is 27 MB at 640×480, written and read again every frame.
#[derive(Debug, Clone)]
pub struct PixelFeatures<'a> {
    pub width: usize,
    pub height: usize,
    pub planes: Vec<(&'a [f32], f32)>,
}

impl PixelFeatures<'_> {
    /// The number of channels compared.
    pub fn channels(&self) -> usize {
        self.planes.len()
    }
}

/// The 8-neighbour edges of an image (each pair once) sorted by weight, ties in scan
/// order. An edge is its weight and `4 × pixel + direction` (right, down, down-right,
/// down-left), 8 bytes instead of a pair of pixels' 12: the list is read twice per scale.
#[derive(Debug, Clone)]
pub struct Edges {
    width: usize,
    pixels: usize,
    sorted: Vec<(f32, u32)>,
}

impl Edges {
    /// The number of edges.
    pub fn len(&self) -> usize {
        self.sorted.len()
    }

    /// Whether the image has no edges (one pixel, or none).
    pub fn is_empty(&self) -> bool {
        self.sorted.is_empty()
    }

    /// The weight and the two pixels of each edge, in increasing weight.
    pub fn iter(&self) -> impl Iterator<Item = (f32, u32, u32)> + '_ {
        let w = self.width as u32;
        let step = [1, w, w + 1, w.wrapping_sub(1)];
        self.sorted.iter().map(move |&(weight, id)| {
            let a = id >> 2;
            (weight, a, a.wrapping_add(step[(id & 3) as usize]))
        })
    }
}

/// The edges of `features`, sorted (see [`Edges`]). An image has at most 2³⁰ pixels, so
/// that an edge's id fits 32 bits.
pub fn sorted_edges(features: &PixelFeatures<'_>) -> Result<Edges> {
    let (w, h) = (features.width, features.height);
    let pixels = w * h;
    if pixels > 1 << 30 {
        return Err(Error::InvalidInput(format!("a {w}×{h} image is too large to segment (at most 2³⁰ pixels)")));
    }
    if let Some((c, (plane, _))) = features.planes.iter().enumerate().find(|(_, (p, _))| p.len() != pixels) {
        return Err(Error::shape(format!("segmentation channel {c}"), format!("{pixels} values"), plane.len()));
    }
    if pixels == 0 {
        return Ok(Edges { width: w, pixels, sorted: Vec::new() });
    }
    // Every row but the last has 4w − 3 edges (no right edge at its end, no down-left
    // one at its start), the last w − 1: rows fill their own slices in parallel, in
    // scan order.
    let per_row = 4 * w - 3;
    let mut sorted = vec![(0.0f32, 0u32); (h - 1) * per_row + (w - 1)];
    let (upper, last) = sorted.split_at_mut((h - 1) * per_row);
    upper
        .par_chunks_mut(per_row)
        .enumerate()
        .for_each_init(|| vec![0.0f32; 4 * w], |sums, (y, out)| row_edges(features, y, sums, out));
    row_edges(features, h - 1, &mut vec![0.0f32; 4 * w], last);
    // A stable radix sort on the weight: ties keep their (deterministic) scan order.
    radsort::sort_by_key(&mut sorted, |e| e.0);
    Ok(Edges { width: w, pixels, sorted })
}

/// Row `y`'s edges to its right and, but on the last row, to the row below, into `out`
/// in scan order. Each distance is the square root of the squared differences summed
/// over the channels in their order, accumulated plane by plane so that each loop runs
/// along a row.
fn row_edges(features: &PixelFeatures<'_>, y: usize, sums: &mut [f32], out: &mut [(f32, u32)]) {
    let w = features.width;
    let has_below = y + 1 < features.height;
    sums.fill(0.0);
    let (right, rest) = sums.split_at_mut(w);
    let (down, rest) = rest.split_at_mut(w);
    let (down_right, down_left) = rest.split_at_mut(w);
    for &(plane, weight) in &features.planes {
        let here = &plane[y * w..(y + 1) * w];
        let square = |a: f32, b: f32| {
            let d = a * weight - b * weight;
            d * d
        };
        for ((s, &a), &b) in right.iter_mut().zip(here).zip(&here[1..]) {
            *s += square(a, b);
        }
        if !has_below {
            continue;
        }
        let below = &plane[(y + 1) * w..(y + 2) * w];
        for ((s, &a), &b) in down.iter_mut().zip(here).zip(below) {
            *s += square(a, b);
        }
        for ((s, &a), &b) in down_right.iter_mut().zip(here).zip(&below[1..]) {
            *s += square(a, b);
        }
        for ((s, &a), &b) in down_left[1..].iter_mut().zip(&here[1..]).zip(below) {
            *s += square(a, b);
        }
    }
    let mut k = 0;
    let mut push = |sum: f32, id: usize| {
        out[k] = (sum.sqrt(), id as u32);
        k += 1;
    };
    for x in 0..w {
        let id = 4 * (y * w + x);
        if x + 1 < w {
            push(right[x], id);
        }
        if !has_below {
            continue;
        }
        push(down[x], id + 1);
        if x + 1 < w {
            push(down_right[x], id + 2);
        }
        if x > 0 {
            push(down_left[x], id + 3);
        }
    }
}

/// One segmentation at `scale` (larger → larger segments), components under
/// `min_size` pixels merged away. Returns (label per pixel, number of labels).
pub fn segment(edges: &Edges, scale: f32, min_size: usize) -> Segmentation {
    let n = edges.pixels;
    let mut forest = Forest::new(n);
    for (weight, a, b) in edges.iter() {
        let (ra, rb) = (forest.find(a), forest.find(b));
        if ra != rb {
            let limit_a = forest.internal[ra as usize] + scale / forest.size[ra as usize] as f32;
            let limit_b = forest.internal[rb as usize] + scale / forest.size[rb as usize] as f32;
            if weight <= limit_a.min(limit_b) {
                forest.union(ra, rb, weight);
            }
        }
    }
    // Components under `min_size` merge along their lightest edges; once none is left,
    // the remaining edges would merge nothing, so the pass stops there.
    let min_size = min_size as u32;
    let is_small = |size: u32| usize::from(size < min_size);
    let mut small: usize = (0..n).filter(|&i| forest.parent[i] == i as u32).map(|i| is_small(forest.size[i])).sum();
    for (weight, a, b) in edges.iter() {
        if small == 0 {
            break;
        }
        let (ra, rb) = (forest.find(a), forest.find(b));
        let (size_a, size_b) = (forest.size[ra as usize], forest.size[rb as usize]);
        if ra != rb && (size_a < min_size || size_b < min_size) {
            forest.union(ra, rb, weight);
            small = small + is_small(size_a + size_b) - is_small(size_a) - is_small(size_b);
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
/// `feature_weight`/√C so the features weigh `feature_weight` in all.
pub fn colour_feature_values<'a>(
    image: &RgbImage,
    features: &'a FeatureMap,
    colour_sigma: f32,
    feature_weight: f32,
) -> Result<ColourFeatureValues<'a>> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    features.check_size_of(image)?;
    features.check_finite()?;
    let lab = imost_imaging::lab::rgb_to_lab(image);
    let lab = lab.map(|plane| {
        let scaled: Vec<f32> = plane.iter().map(|v| v / 100.0).collect();
        if colour_sigma > 0.0 { imost_imaging::blur::gaussian(&scaled, w, h, colour_sigma) } else { scaled }
    });
    let feature_channels = if feature_weight > 0.0 { features.channels() } else { 0 };
    let feature_scale = feature_weight / (feature_channels.max(1) as f32).sqrt();
    Ok(ColourFeatureValues { width: w, height: h, lab, features, feature_channels, feature_scale })
}

/// The values of [`colour_feature_values`]: the colour planes it made and the dense
/// features it weighs.
#[derive(Debug, Clone)]
pub struct ColourFeatureValues<'a> {
    width: usize,
    height: usize,
    lab: [Vec<f32>; 3],
    features: &'a FeatureMap,
    feature_channels: usize,
    feature_scale: f32,
}

impl ColourFeatureValues<'_> {
    pub fn view(&self) -> PixelFeatures<'_> {
        let colour = self.lab.iter().map(|plane| (plane.as_slice(), 1.0));
        let features = (0..self.feature_channels).map(|c| (self.features.channel(c), self.feature_scale));
        PixelFeatures { width: self.width, height: self.height, planes: colour.chain(features).collect() }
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
    pub fn segment_with_values<'a>(
        &self,
        image: &RgbImage,
        features: &'a FeatureMap,
    ) -> Result<(ColourFeatureValues<'a>, Vec<Segmentation>)> {
        let pixels = image.width() as usize * image.height() as usize;
        let values = colour_feature_values(image, features, self.colour_sigma, self.feature_weight)?;
        let edges = sorted_edges(&values.view())?;
        let min_size = ((pixels as f64 * self.min_segment_fraction).round() as usize).max(1);
        let segmentations = self.scales.par_iter().map(|&scale| segment(&edges, scale, min_size)).collect();
        Ok((values, segmentations))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A 6×4 image: left half value 0, right half value 1, with faint noise.
    fn halves() -> Vec<f32> {
        (0..24).map(|i| if i % 6 < 3 { 0.01 * (i % 2) as f32 } else { 1.0 - 0.01 * (i % 3) as f32 }).collect()
    }

    #[test]
    fn two_regions_give_two_segments_and_a_huge_scale_gives_one() {
        let values = halves();
        let features = PixelFeatures { width: 6, height: 4, planes: vec![(&values, 1.0)] };
        let edges = sorted_edges(&features).unwrap();
        assert_eq!(edges.len(), 5 * 4 + 6 * 3 + 2 * 5 * 3);
        let (labels, count) = segment(&edges, 0.5, 1);
        assert_eq!(count, 2);
        for (i, &label) in labels.iter().enumerate() {
            assert_eq!(label, if i % 6 < 3 { labels[0] } else { labels[3] }, "pixel {i}");
        }
        assert_eq!(segment(&edges, 1000.0, 1).1, 1);
        // Tiny components are merged into a neighbour.
        let (_, count) = segment(&edges, 0.0, 13);
        assert_eq!(count, 1);
    }

    #[test]
    fn a_channel_of_the_wrong_size_is_an_error() {
        let values = halves();
        let features = PixelFeatures { width: 6, height: 4, planes: vec![(&values, 1.0), (&values[..20], 1.0)] };
        let message = sorted_edges(&features).unwrap_err().to_string();
        assert!(message.contains("channel 1"), "{message}");
    }

    /// The segmentation as it was written first: the values pixel-major, an edge a
    /// pair of pixels, the small components' pass over every edge.
    fn pixel_major_segmentations(features: &PixelFeatures<'_>, scales: &[f32], min_size: usize) -> Vec<Segmentation> {
        let (w, h, c) = (features.width, features.height, features.channels());
        let values: Vec<f32> =
            (0..w * h).flat_map(|i| features.planes.iter().map(move |(plane, weight)| plane[i] * weight)).collect();
        let at = |i: usize| &values[i * c..(i + 1) * c];
        let distance = |a: usize, b: usize| at(a).iter().zip(at(b)).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt();
        let mut edges = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut push = |j: usize| edges.push((distance(i, j), i as u32, j as u32));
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
        }
        edges.sort_by(|a, b| a.0.total_cmp(&b.0));
        scales
            .iter()
            .map(|&scale| {
                let mut forest = Forest::new(w * h);
                for &(weight, a, b) in &edges {
                    let (ra, rb) = (forest.find(a), forest.find(b));
                    if ra != rb {
                        let limit_a = forest.internal[ra as usize] + scale / forest.size[ra as usize] as f32;
                        let limit_b = forest.internal[rb as usize] + scale / forest.size[rb as usize] as f32;
                        if weight <= limit_a.min(limit_b) {
                            forest.union(ra, rb, weight);
                        }
                    }
                }
                for &(weight, a, b) in &edges {
                    let (ra, rb) = (forest.find(a), forest.find(b));
                    let small = |r: u32| forest.size[r as usize] < min_size as u32;
                    if ra != rb && (small(ra) || small(rb)) {
                        forest.union(ra, rb, weight);
                    }
                }
                let mut label_of_root = vec![u32::MAX; w * h];
                let mut count = 0;
                let labels = (0..(w * h) as u32)
                    .map(|pixel| {
                        let root = forest.find(pixel) as usize;
                        if label_of_root[root] == u32::MAX {
                            label_of_root[root] = count;
                            count += 1;
                        }
                        label_of_root[root]
                    })
                    .collect();
                (labels, count as usize)
            })
            .collect()
    }

    #[test]
    fn channel_major_edges_segment_as_the_pixel_major_pairs_did() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        // Odd sizes, one row, one column; blocks of a few levels with noise, so that
        // weights tie (quantised levels) and segments of every size form.
        for (w, h, channels) in [(37, 23, 3), (64, 48, 22), (1, 9, 2), (11, 1, 4), (2, 2, 1), (80, 61, 5)] {
            let planes: Vec<Vec<f32>> = (0..channels)
                .map(|c| {
                    (0..w * h)
                        .map(|i| {
                            let block = ((i % w) / 7 + (i / w) / 5 + c) % 3;
                            let noise =
                                if rng.random_bool(0.5) { f32::from(rng.random_range(0u8..4)) * 0.01 } else { 0.0 };
                            block as f32 * 0.3 + noise
                        })
                        .collect()
                })
                .collect();
            let weights = [1.0, 1.0, 1.0, 0.05, 0.05, 0.05, 0.05];
            let features = PixelFeatures {
                width: w,
                height: h,
                planes: planes.iter().enumerate().map(|(c, p)| (p.as_slice(), weights[c.min(6)])).collect(),
            };
            let edges = sorted_edges(&features).unwrap();
            let scales = [0.0, 0.05, 0.5, 2.0, 8.0];
            for min_size in [1, 3, 40] {
                let expected = pixel_major_segmentations(&features, &scales, min_size);
                for (&scale, expected) in scales.iter().zip(&expected) {
                    assert_eq!(
                        &segment(&edges, scale, min_size),
                        expected,
                        "{w}×{h}×{channels}, k {scale}, min {min_size}"
                    );
                }
            }
        }
    }
}

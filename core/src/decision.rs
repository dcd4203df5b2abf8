//! The decision threshold: the paper's fixed 0.5, or one that follows the scene (issue 29).
//!
//! Within a scene the learner ranks pixels well (AUROC 0.97 on scenes where the IoU at
//! 0.5 is 0.67), but the score's scale moves from scene to scene, and the confidence gate
//! moves it further, so no single threshold serves a whole walk. The rules here choose a
//! threshold per image from what the run itself has (its memory's labels, or the image's
//! own scores), never from test masks, and then recentre the map so that threshold sits
//! at [`DECISION_THRESHOLD`]: every metric, overlay and caller reads the decision at 0.5
//! as before, and the ranking within the image is unchanged.

use crate::error::{ConfigError, require_at_least};
use crate::mask::ScoreMap;
use crate::metrics::DECISION_THRESHOLD;

/// How the threshold of each image is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThresholdRule {
    /// 0.5 on every image, the paper's.
    #[default]
    Fixed,
    /// The threshold that best separates the labelled pixels of the memory nodes whose
    /// scene statistics V (eq. 2's divergence) are nearest the image's: the run's own
    /// labels, on the scene it is looking at.
    NearestNodes,
    /// Otsu's split of the image's own scores: no labels at all.
    Otsu,
    /// The mean of the two above (either alone where the other has no answer): the
    /// image's own split, pulled towards where the run's labels put it.
    OtsuAndNodes,
    /// One of the image's own splits (Otsu's two-class split and the two of its
    /// three-class split, [`split_candidates`]), the one calling the share of the image
    /// traversable nearest the share the masks of the nearest memory nodes called
    /// traversable: the image's levels say where a cut can go, the run's labels say how
    /// much ground the scene shows (docs/experiments/034).
    LevelsByShare,
}

impl ThresholdRule {
    /// Whether the rule reads the memory's nodes (and so needs the memory to decide).
    pub fn reads_nodes(self) -> bool {
        matches!(self, Self::NearestNodes | Self::OtsuAndNodes | Self::LevelsByShare)
    }
}

/// The `[decision]` table of a variant.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecisionConfig {
    /// Default `fixed`.
    pub threshold: ThresholdRule,
    /// Memory nodes whose labelled pixels choose an image's threshold (`nearest_nodes`).
    /// Default 8, a batch's worth.
    pub neighbours: usize,
    /// Memory nodes drawn (with the memory's own sampling, from a generator of its own)
    /// to choose among (`nearest_nodes`). Default 64.
    pub calibration_nodes: usize,
    /// The lowest and highest threshold a rule may choose, so that one image with one
    /// class in sight is not split in two. Default 0.2 and 0.8.
    pub lowest: f64,
    pub highest: f64,
    /// Otsu splits whatever it is shown, so a view of ground alone loses its lower-scoring
    /// part. When the class below Otsu's split averages at least this score, the learner
    /// calls both of Otsu's classes traversable and the image is taken to show ground
    /// alone: it keeps the fixed 0.5. Absent (the default): no such test.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground_alone_above: Option<f64>,
    /// The same for a view with no ground in it (a wall, the sky): when the class above
    /// Otsu's split averages below this score, the image keeps the fixed 0.5. It must sit
    /// below what the confidence gate leaves of a dim scene's ground, which Otsu's split is
    /// there to find. Absent (the default): no such test.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub no_ground_below: Option<f64>,
    /// Choose and apply the threshold on the learner's map before the refiner averages it
    /// over segments, so the nodes' rule reads the scale it was chosen on (their pixels
    /// are scored unrefined) and a segment spanning two levels is averaged after the
    /// decision. Default false: the refined map is decided (docs/experiments/033).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub before_refiner: bool,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        Self {
            threshold: ThresholdRule::Fixed,
            neighbours: 8,
            calibration_nodes: 64,
            lowest: 0.2,
            highest: 0.8,
            ground_alone_above: None,
            no_ground_below: None,
            before_refiner: false,
        }
    }
}

impl DecisionConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        require_at_least("neighbours", self.neighbours, 1)?;
        require_at_least("calibration_nodes", self.calibration_nodes, 1)?;
        for (key, value) in [("lowest", self.lowest), ("highest", self.highest)] {
            if !(value.is_finite() && value > 0.0 && value < 1.0) {
                return Err(ConfigError::invalid(key, format!("must lie strictly between 0 and 1, found {value}")));
            }
        }
        for (key, value) in [("ground_alone_above", self.ground_alone_above), ("no_ground_below", self.no_ground_below)]
        {
            if let Some(value) = value
                && !(value.is_finite() && value > 0.0 && value <= 1.0)
            {
                return Err(ConfigError::invalid(key, format!("must lie in (0, 1], found {value}")));
            }
        }
        if self.lowest > self.highest {
            return Err(ConfigError::invalid(
                "lowest",
                format!("must not exceed highest ({}), found {}", self.highest, self.lowest),
            ));
        }
        Ok(())
    }

    /// `threshold` held within [`lowest`, `highest`].
    pub fn bounded(&self, threshold: f32) -> f32 {
        threshold.clamp(self.lowest as f32, self.highest as f32)
    }

    /// Otsu's threshold of an image's `values`, or `None` (the fixed 0.5) where a
    /// one-class test ([`Self::ground_alone_above`], [`Self::no_ground_below`]) finds that
    /// both of its classes are one.
    pub fn otsu(&self, values: &[f32]) -> Option<f32> {
        let split = otsu_split(values)?;
        let ground_alone = self.ground_alone_above.is_some_and(|above| split.lower_mean >= above);
        let no_ground = self.no_ground_below.is_some_and(|below| split.upper_mean < below);
        (!(ground_alone || no_ground)).then_some(split.threshold)
    }
}

/// The threshold that maximises the mean IoU of both classes over `pairs` of (score,
/// traversable), with a pixel called traversable when its score is at least the
/// threshold; the middle of the best cuts when several tie. `None` unless both classes
/// are present.
pub fn best_split(pairs: &mut [(f32, bool)]) -> Option<f32> {
    let positives = pairs.iter().filter(|(_, t)| *t).count();
    let negatives = pairs.len() - positives;
    if positives == 0 || negatives == 0 || pairs.iter().any(|(s, _)| !s.is_finite()) {
        return None;
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (p, n) = (positives as f64, negatives as f64);
    // Cut after the first `i` pixels (the highest scores): they are called traversable.
    let miou = |tp: f64, fp: f64| {
        let fn_ = p - tp;
        let tn = n - fp;
        0.5 * (tp / (p + fp) + tn / (n + fn_))
    };
    let mut cuts: Vec<(f64, f32)> = Vec::new(); // (mIoU, threshold)
    let (mut tp, mut fp) = (0.0, 0.0);
    for i in 0..pairs.len() {
        if pairs[i].1 {
            tp += 1.0
        } else {
            fp += 1.0
        }
        let next = pairs.get(i + 1).map(|(s, _)| *s);
        match next {
            Some(s) if s == pairs[i].0 => continue, // no cut inside a run of equal scores
            Some(s) => cuts.push((miou(tp, fp), 0.5 * (pairs[i].0 + s))),
            None => {}
        }
    }
    // Calling nothing traversable is a cut too (above the highest score).
    cuts.push((miou(0.0, 0.0), pairs[0].0 + f32::EPSILON));
    let best = cuts.iter().map(|(m, _)| *m).fold(f64::NEG_INFINITY, f64::max);
    let mut tied: Vec<f32> = cuts.iter().filter(|(m, _)| *m >= best - 1e-12).map(|(_, t)| *t).collect();
    tied.sort_by(f32::total_cmp);
    Some(tied[tied.len() / 2])
}

/// Otsu's split of an image's scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OtsuSplit {
    pub threshold: f32,
    /// The mean scores of the values below and above the threshold (of their bins'
    /// centres).
    pub lower_mean: f64,
    pub upper_mean: f64,
}

/// Otsu's threshold of `values` in [0, 1]: the split of a 256-bin histogram with the
/// largest between-class variance. `None` when every value falls in one bin.
pub fn otsu(values: &[f32]) -> Option<f32> {
    otsu_split(values).map(|split| split.threshold)
}

/// [`otsu`]'s split with the mean score of each of its two classes.
pub fn otsu_split(values: &[f32]) -> Option<OtsuSplit> {
    const BINS: usize = HISTOGRAM_BINS;
    let histogram = histogram(values);
    let total: u64 = histogram.iter().sum();
    if histogram.iter().filter(|&&c| c > 0).count() < 2 {
        return None;
    }
    let centre = |bin: usize| (bin as f64 + 0.5) / BINS as f64;
    let sum_all: f64 = histogram.iter().enumerate().map(|(b, &c)| c as f64 * centre(b)).sum();
    let (mut below, mut sum_below) = (0.0f64, 0.0f64);
    let (mut best, mut best_bin, mut means) = (-1.0f64, 0usize, (0.0f64, 0.0f64));
    for (bin, &count) in histogram.iter().enumerate().take(BINS - 1) {
        below += count as f64;
        sum_below += count as f64 * centre(bin);
        let above = total as f64 - below;
        if below == 0.0 || above == 0.0 {
            continue;
        }
        let between = below * above * (sum_below / below - (sum_all - sum_below) / above).powi(2);
        if between > best {
            (best, best_bin, means) = (between, bin, (sum_below / below, (sum_all - sum_below) / above));
        }
    }
    Some(OtsuSplit { threshold: (best_bin + 1) as f32 / BINS as f32, lower_mean: means.0, upper_mean: means.1 })
}

/// The bins of every histogram of scores here: Otsu's two- and three-class splits.
const HISTOGRAM_BINS: usize = 256;

/// A histogram of `values` clamped to [0, 1] (non-finite ones left out).
fn histogram(values: &[f32]) -> [u64; HISTOGRAM_BINS] {
    let mut histogram = [0u64; HISTOGRAM_BINS];
    for &v in values.iter().filter(|v| v.is_finite()) {
        histogram[((v.clamp(0.0, 1.0) * HISTOGRAM_BINS as f32) as usize).min(HISTOGRAM_BINS - 1)] += 1;
    }
    histogram
}

/// Otsu's split of `values` in [0, 1] into three classes: the two thresholds (lower
/// first) of a 256-bin histogram with the largest between-class variance, each class
/// holding at least one value. `None` with fewer than three occupied bins.
pub fn otsu_levels(values: &[f32]) -> Option<(f32, f32)> {
    let histogram = histogram(values);
    if histogram.iter().filter(|&&c| c > 0).count() < 3 {
        return None;
    }
    let centre = |bin: usize| (bin as f64 + 0.5) / HISTOGRAM_BINS as f64;
    // Prefix sums of counts and of count × centre: class k spans bins [a, b).
    let mut counts = [0.0f64; HISTOGRAM_BINS + 1];
    let mut sums = [0.0f64; HISTOGRAM_BINS + 1];
    for (bin, &count) in histogram.iter().enumerate() {
        counts[bin + 1] = counts[bin] + count as f64;
        sums[bin + 1] = sums[bin] + count as f64 * centre(bin);
    }
    // Σ n_k μ_k² is the between-class variance up to terms that do not depend on the cuts.
    let class = |a: usize, b: usize| {
        let n = counts[b] - counts[a];
        (n > 0.0).then(|| (sums[b] - sums[a]).powi(2) / n)
    };
    let mut best: Option<(f64, usize, usize)> = None;
    for low in 1..HISTOGRAM_BINS - 1 {
        let Some(first) = class(0, low) else { continue };
        for high in low + 1..HISTOGRAM_BINS {
            let (Some(second), Some(third)) = (class(low, high), class(high, HISTOGRAM_BINS)) else { continue };
            let score = first + second + third;
            if best.is_none_or(|(b, _, _)| score > b) {
                best = Some((score, low, high));
            }
        }
    }
    best.map(|(_, low, high)| (low as f32 / HISTOGRAM_BINS as f32, high as f32 / HISTOGRAM_BINS as f32))
}

/// The cuts an image's own scores offer: Otsu's two-class split and the two thresholds of
/// its three-class split ([`otsu_levels`]), lowest first, without repeats.
pub fn split_candidates(values: &[f32]) -> Vec<f32> {
    let mut candidates: Vec<f32> = otsu(values).into_iter().collect();
    if let Some((low, high)) = otsu_levels(values) {
        candidates.extend([low, high]);
    }
    candidates.sort_by(f32::total_cmp);
    candidates.dedup();
    candidates
}

/// Of `candidates`, the threshold that calls the share of `values` traversable (at or
/// above it) nearest `share`; the lower of two equally near. `None` without candidates.
pub fn nearest_share(values: &[f32], candidates: &[f32], share: f64) -> Option<f32> {
    let total = values.len().max(1) as f64;
    let called = |t: f32| values.iter().filter(|&&v| v >= t).count() as f64 / total;
    candidates
        .iter()
        .copied()
        .map(|t| ((called(t) - share).abs(), t))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, t)| t)
}

/// The mean of the thresholds that have an answer; `None` when none has.
pub fn mean_of(thresholds: &[Option<f32>]) -> Option<f32> {
    let known: Vec<f32> = thresholds.iter().flatten().copied().collect();
    (!known.is_empty()).then(|| known.iter().sum::<f32>() / known.len() as f32)
}

/// `map` with `threshold` moved to [`DECISION_THRESHOLD`] by two linear pieces, so a pixel
/// at or above the threshold is called traversable and the order of scores is kept.
pub fn recentre(map: &ScoreMap, threshold: f32) -> crate::Result<ScoreMap> {
    let t = threshold.clamp(1e-6, 1.0 - 1e-6);
    let half = DECISION_THRESHOLD;
    let values = map
        .values()
        .iter()
        .map(|&v| if v < t { half * v / t } else { half + (1.0 - half) * (v - t) / (1.0 - t) })
        .map(|v| v.clamp(0.0, 1.0))
        .collect();
    ScoreMap::new(map.width(), map.height(), values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_split_separates_what_can_be_separated() {
        let mut pairs = vec![(0.9, true), (0.8, true), (0.35, true), (0.3, false), (0.1, false), (0.05, false)];
        let t = best_split(&mut pairs).unwrap();
        assert!(t > 0.3 && t <= 0.35, "between the lowest positive and the highest negative: {t}");
        // Overlapping classes: the cut that the mean IoU of both prefers, not the 0.5.
        let mut shifted = vec![(0.45, true), (0.42, true), (0.40, true), (0.38, false), (0.2, false), (0.1, false)];
        let t = best_split(&mut shifted).unwrap();
        assert!(t > 0.38 && t <= 0.40, "{t}");
        assert_eq!(best_split(&mut [(0.2, true), (0.7, true)]), None, "one class only");
        assert_eq!(best_split(&mut [(f32::NAN, true), (0.7, false)]), None);
    }

    #[test]
    fn otsu_finds_the_valley_of_two_modes() {
        let values: Vec<f32> = (0..100).map(|i| if i % 2 == 0 { 0.1 } else { 0.6 }).collect();
        let t = otsu(&values).unwrap();
        assert!(t > 0.1 && t <= 0.6, "{t}");
        assert_eq!(otsu(&[0.3; 10]), None);
        assert_eq!(mean_of(&[Some(0.2), None, Some(0.4)]), Some((0.2f32 + 0.4) / 2.0));
        assert_eq!(mean_of(&[None, None]), None);
    }

    #[test]
    fn three_levels_give_two_cuts_and_the_share_chooses_between_them() {
        // Sky at 0.02 (a tenth), grass at 0.3 (half), a path at 0.9 (the rest), as a
        // refined map of the road verge (docs/experiments/034).
        let values: Vec<f32> = (0..100)
            .map(|i| match i {
                0..10 => 0.02,
                10..60 => 0.3,
                _ => 0.9,
            })
            .collect();
        let (low, high) = otsu_levels(&values).unwrap();
        assert!(low > 0.02 && low <= 0.3, "{low}");
        assert!(high > 0.3 && high <= 0.9, "{high}");
        let candidates = split_candidates(&values);
        assert!(candidates.contains(&low) && candidates.contains(&high), "{candidates:?}");
        assert!(candidates.windows(2).all(|w| w[0] < w[1]), "sorted, no repeats: {candidates:?}");
        // Nodes whose masks called 85 % of their frames traversable take the grass in,
        // nodes that called 45 % leave it out.
        let grass_in = nearest_share(&values, &candidates, 0.85).unwrap();
        assert_eq!(values.iter().filter(|&&v| v >= grass_in).count(), 90);
        let grass_out = nearest_share(&values, &candidates, 0.45).unwrap();
        assert_eq!(values.iter().filter(|&&v| v >= grass_out).count(), 40);
        assert_eq!(nearest_share(&values, &[], 0.5), None);
        // Two levels only: no three-class split, Otsu's is the one candidate.
        let two: Vec<f32> = (0..10).map(|i| if i < 3 { 0.1 } else { 0.8 }).collect();
        assert_eq!(otsu_levels(&two), None);
        assert_eq!(split_candidates(&two), vec![otsu(&two).unwrap()]);
        assert!(ThresholdRule::LevelsByShare.reads_nodes() && !ThresholdRule::Otsu.reads_nodes());
    }

    #[test]
    fn the_one_class_tests_keep_a_view_of_one_class_whole() {
        let modes =
            |low: f32, high: f32| -> Vec<f32> { (0..99).map(|i| if i % 3 == 0 { low } else { high }).collect() };
        let plain = DecisionConfig::default();
        let tested =
            DecisionConfig { ground_alone_above: Some(0.5), no_ground_below: Some(0.3), ..DecisionConfig::default() };
        // Two modes of ground (0.6 and 0.95): Otsu splits them; the test sees that the
        // learner calls the lower one traversable too and keeps the fixed 0.5.
        let ground = modes(0.6, 0.95);
        let split = otsu_split(&ground).unwrap();
        assert!(split.threshold > 0.6 && split.threshold <= 0.95, "{split:?}");
        assert!((split.lower_mean - 0.6).abs() < 1.0 / 256.0 && (split.upper_mean - 0.95).abs() < 1.0 / 256.0);
        assert_eq!(plain.otsu(&ground), Some(split.threshold));
        assert_eq!(tested.otsu(&ground), None);
        // A wall and the sky (0.02 and 0.2): nothing the learner calls ground.
        let wall = modes(0.02, 0.2);
        assert!(plain.otsu(&wall).is_some());
        assert_eq!(tested.otsu(&wall), None);
        // Ground and sky, the ground bright or dimmed by the gate: Otsu's split stands.
        for (sky, ground) in [(0.05, 0.7), (0.05, 0.4)] {
            let both = modes(sky, ground);
            assert_eq!(tested.otsu(&both), otsu(&both));
            assert!(tested.otsu(&both).is_some());
        }
        for bad in [0.0, 1.5, f64::NAN] {
            for key in ["ground_alone_above", "no_ground_below"] {
                let mut config = DecisionConfig::default();
                *(if key == "ground_alone_above" {
                    &mut config.ground_alone_above
                } else {
                    &mut config.no_ground_below
                }) = Some(bad);
                assert!(config.validate().unwrap_err().to_string().contains(key), "{key} {bad}");
            }
        }
    }

    #[test]
    fn recentring_moves_the_threshold_to_one_half_and_keeps_the_order() {
        let map = ScoreMap::new(4, 1, vec![0.1, 0.3, 0.35, 0.9]).unwrap();
        let moved = recentre(&map, 0.3).unwrap();
        let v = moved.values();
        assert!((v[1] - 0.5).abs() < 1e-6);
        assert!(v[0] < 0.5 && v[2] > 0.5);
        assert!(v.windows(2).all(|w| w[0] < w[1]));
        assert!((v[3] - (0.5 + 0.5 * 0.6 / 0.7)).abs() < 1e-6);
        assert_eq!(recentre(&map, 0.5).unwrap().values(), map.values());
    }

    #[test]
    fn bounds_are_checked_and_applied() {
        let config = DecisionConfig::default();
        assert!(config.validate().is_ok());
        assert_eq!(config.bounded(0.05), 0.2);
        assert_eq!(config.bounded(0.95), 0.8);
        let bad = DecisionConfig { lowest: 0.9, highest: 0.8, ..DecisionConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("lowest"));
        let bad = DecisionConfig { highest: 1.0, ..DecisionConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("highest"));
    }
}

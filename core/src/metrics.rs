//! Binary traversability metrics (paper Sec. IV-C): AUROC, the optimal threshold α and
//! its bias β = |0.5 − α|, and precision, recall, F1 and IoU at the 0.5 decision threshold;
//! beside the paper's traversable-class figures, the non-traversable class's IoU and
//! recall and the mean IoU of both classes (`miou`, issue 28), and the two constant
//! maps every figure must beat ([`Confusion::everything_traversable`],
//! [`Confusion::nothing_traversable`]).
//! Calibration: the expected calibration error over [`RELIABILITY_BINS`] equal-width
//! bins of the score and the reliability diagram's bins (issue 18). Pixels labelled
//! [`Label::Unknown`] are ignored. [`ContinualMetrics`] holds the
//! continual protocol's accuracy matrix, forgetting and backward transfer.

use crate::error::{Error, Result};
use crate::mask::Label;

/// Scores at or above this are predicted traversable.
pub const DECISION_THRESHOLD: f32 = 0.5;

/// Equal-width score bins of the calibration error and the reliability diagram.
pub const RELIABILITY_BINS: usize = 10;

/// One bin of the reliability diagram: the labelled pixels whose score fell in
/// `[lower, upper)` (the last bin includes 1).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReliabilityBin {
    pub lower: f64,
    pub upper: f64,
    pub pixels: u64,
    /// Mean score of the bin's pixels; `None` when empty.
    pub mean_score: Option<f64>,
    /// Share of the bin's pixels that are traversable; `None` when empty.
    pub traversable_share: Option<f64>,
}

/// The metrics of one evaluation. A value is `None` where it is undefined (AUROC with
/// one class only, precision with no positive prediction, ...).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BinaryMetrics {
    pub auroc: Option<f64>,
    /// Threshold of the ROC point nearest (0, 1) by Euclidean distance of (FPR, 1 − TPR).
    pub alpha: Option<f64>,
    /// |0.5 − α|.
    pub beta: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub f1: Option<f64>,
    /// IoU of the traversable class (the paper's IoU).
    pub iou: Option<f64>,
    /// IoU of the non-traversable class: TN / (TN + FP + FN). `None` in reports written
    /// before it existed.
    #[serde(default)]
    pub iou_not_traversable: Option<f64>,
    /// Mean IoU of both classes (over the classes whose IoU is defined), so that calling
    /// every pixel traversable scores at most one half.
    #[serde(default)]
    pub miou: Option<f64>,
    /// Recall of the non-traversable class (specificity): TN / (TN + FP).
    #[serde(default)]
    pub recall_not_traversable: Option<f64>,
    /// Labelled traversable pixels.
    pub positives: u64,
    /// Labelled non-traversable pixels.
    pub negatives: u64,
    /// Expected calibration error: Σ over bins of (pixels in bin / all) · |mean score −
    /// traversable share|. `None` with no labelled pixel (and in reports written before
    /// it existed).
    #[serde(default)]
    pub ece: Option<f64>,
    /// The reliability diagram, [`RELIABILITY_BINS`] bins.
    #[serde(default)]
    pub reliability: Vec<ReliabilityBin>,
}

/// Pixel counts of a prediction at the decision threshold against the truth.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Confusion {
    pub true_positive: u64,
    pub false_positive: u64,
    pub false_negative: u64,
    pub true_negative: u64,
}

impl Confusion {
    /// The map that calls every labelled pixel traversable, on `positives` traversable
    /// and `negatives` non-traversable pixels: the floor a model that gave up on the
    /// other class reaches.
    pub fn everything_traversable(positives: u64, negatives: u64) -> Self {
        Self { true_positive: positives, false_positive: negatives, ..Self::default() }
    }

    /// The map that calls nothing traversable.
    pub fn nothing_traversable(positives: u64, negatives: u64) -> Self {
        Self { false_negative: positives, true_negative: negatives, ..Self::default() }
    }

    /// Adds another set of counts (pixels of other frames) to these.
    pub fn merge(&mut self, other: &Confusion) {
        self.true_positive += other.true_positive;
        self.false_positive += other.false_positive;
        self.false_negative += other.false_negative;
        self.true_negative += other.true_negative;
    }

    /// Counts one pixel: predicted traversable or not, truly traversable or not.
    pub fn add(&mut self, predicted: bool, truth: bool) {
        self.add_many(predicted, truth, 1);
    }

    /// Counts `pixels` pixels of one prediction and truth.
    pub fn add_many(&mut self, predicted: bool, truth: bool, pixels: u64) {
        match (predicted, truth) {
            (true, true) => self.true_positive += pixels,
            (true, false) => self.false_positive += pixels,
            (false, true) => self.false_negative += pixels,
            (false, false) => self.true_negative += pixels,
        }
    }

    fn ratio(numerator: u64, denominator: u64) -> Option<f64> {
        (denominator > 0).then(|| numerator as f64 / denominator as f64)
    }

    pub fn precision(&self) -> Option<f64> {
        Self::ratio(self.true_positive, self.true_positive + self.false_positive)
    }

    /// Recall of the traversable class.
    pub fn recall(&self) -> Option<f64> {
        Self::ratio(self.true_positive, self.true_positive + self.false_negative)
    }

    /// Recall of the non-traversable class.
    pub fn recall_not_traversable(&self) -> Option<f64> {
        Self::ratio(self.true_negative, self.true_negative + self.false_positive)
    }

    pub fn f1(&self) -> Option<f64> {
        Self::ratio(2 * self.true_positive, 2 * self.true_positive + self.false_positive + self.false_negative)
    }

    /// IoU of the traversable class.
    pub fn iou(&self) -> Option<f64> {
        Self::ratio(self.true_positive, self.true_positive + self.false_positive + self.false_negative)
    }

    /// IoU of the non-traversable class.
    pub fn iou_not_traversable(&self) -> Option<f64> {
        Self::ratio(self.true_negative, self.true_negative + self.false_positive + self.false_negative)
    }

    /// Mean of both classes' IoU, over those defined (a class with no labelled pixel and
    /// none predicted has none).
    pub fn miou(&self) -> Option<f64> {
        let defined: Vec<f64> = [self.iou(), self.iou_not_traversable()].into_iter().flatten().collect();
        (!defined.is_empty()).then(|| defined.iter().sum::<f64>() / defined.len() as f64)
    }
}

/// A frame's scores and labels cover the same pixels, and every score is finite.
fn check_scored(scores: &[f32], labels: &[Label]) -> Result<()> {
    if scores.len() != labels.len() {
        return Err(Error::shape(
            "metrics input",
            format!("{} labels", labels.len()),
            format!("{} scores", scores.len()),
        ));
    }
    match scores.iter().find(|s| !s.is_finite()) {
        Some(bad) => Err(Error::InvalidInput(format!("prediction holds a non-finite score {bad}"))),
        None => Ok(()),
    }
}

/// Thresholds the image's best threshold is sought among: `k / THRESHOLD_STEPS` for
/// `k` in `0..=THRESHOLD_STEPS`.
pub const THRESHOLD_STEPS: usize = 1000;

/// One image's counts at the threshold, of [`THRESHOLD_STEPS`]` + 1` evenly spaced in
/// [0, 1], that gives it the highest `miou`, chosen with its own truth: a ceiling of
/// what any rule that picks a threshold per image (issue 29's `[decision]`) can reach
/// with the map's ranking as it is, like the optimal image scale (OIS) of edge
/// detection benchmarks. A diagnostic: it reads the test masks, so it never chooses
/// anything. Returns the threshold (above 1 where calling nothing traversable is best)
/// and the counts; `None` with no labelled pixel.
pub fn best_image_threshold(scores: &[f32], labels: &[Label]) -> Result<Option<(f64, Confusion)>> {
    check_scored(scores, labels)?;
    // Pixels per class at each level: a pixel at level l is called traversable by the
    // thresholds k <= l.
    let mut levels = vec![[0u64; 2]; THRESHOLD_STEPS + 1];
    for (&score, label) in scores.iter().zip(labels) {
        let at = match label {
            Label::Traversable => 1,
            Label::NotTraversable => 0,
            Label::Unknown => continue,
        };
        let level = (f64::from(score).clamp(0.0, 1.0) * THRESHOLD_STEPS as f64).floor() as usize;
        levels[level.min(THRESHOLD_STEPS)][at] += 1;
    }
    let (negatives, positives) = levels.iter().fold((0, 0), |(n, p), l| (n + l[0], p + l[1]));
    if negatives + positives == 0 {
        return Ok(None);
    }
    // From the highest threshold down, each level's pixels become called traversable.
    let mut counts = Confusion::nothing_traversable(positives, negatives);
    let mut best = (THRESHOLD_STEPS as f64 + 1.0, counts);
    let mut best_miou = counts.miou().unwrap_or(0.0);
    for k in (0..=THRESHOLD_STEPS).rev() {
        let [n, p] = levels[k];
        counts.true_positive += p;
        counts.false_negative -= p;
        counts.false_positive += n;
        counts.true_negative -= n;
        let miou = counts.miou().unwrap_or(0.0);
        if miou > best_miou {
            (best_miou, best) = (miou, (k as f64, counts));
        }
    }
    Ok(Some((best.0 / THRESHOLD_STEPS as f64, best.1)))
}

/// Collects scored pixels over many frames, then computes [`BinaryMetrics`] exactly.
///
/// The pixels are kept as runs of equal neighbours in the order they came: a mask's
/// pixels (an annotation) and a segment-averaged map's come in long runs, so a walk's
/// annotations take kilobytes where a list of pixels took 8 bytes each (a gigabyte for
/// 410 frames at 640×480). Every figure is computed over the runs as it was over the
/// pixels, bit for bit.
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    runs: Vec<Run>,
}

/// `count` consecutive labelled pixels of the same score (bit for bit) and truth.
#[derive(Debug, Clone, Copy)]
struct Run {
    score: f32,
    positive: bool,
    count: u32,
}

impl MetricsAccumulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one frame; `scores` and `labels` are row-major over the same pixels.
    pub fn push(&mut self, scores: &[f32], labels: &[Label]) -> Result<()> {
        check_scored(scores, labels)?;
        for (&score, label) in scores.iter().zip(labels) {
            match label {
                Label::Traversable => self.add(score, true),
                Label::NotTraversable => self.add(score, false),
                Label::Unknown => {}
            }
        }
        Ok(())
    }

    fn add(&mut self, score: f32, positive: bool) {
        match self.runs.last_mut() {
            Some(run) if run.score.to_bits() == score.to_bits() && run.positive == positive && run.count < u32::MAX => {
                run.count += 1;
            }
            _ => self.runs.push(Run { score, positive, count: 1 }),
        }
    }

    /// Each collected pixel, in the order it came.
    fn each_pixel(&self) -> impl Iterator<Item = (f32, bool)> + '_ {
        self.runs.iter().flat_map(|run| std::iter::repeat_n((run.score, run.positive), run.count as usize))
    }

    /// The collected pixels as bytes (f32 score, then 0 or 1), for checkpoints.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.len() * 5);
        for (score, truth) in self.each_pixel() {
            out.extend_from_slice(&score.to_le_bytes());
            out.push(u8::from(truth));
        }
        out
    }

    /// Reads what [`Self::to_bytes`] wrote; `None` if the length or a flag is wrong.
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if !bytes.len().is_multiple_of(5) {
            return None;
        }
        let mut accumulator = Self::new();
        for c in bytes.chunks_exact(5) {
            match c[4] {
                0 | 1 => accumulator.add(f32::from_le_bytes([c[0], c[1], c[2], c[3]]), c[4] == 1),
                _ => return None,
            }
        }
        Some(accumulator)
    }

    /// Merges another accumulator's pixels into this one.
    pub fn extend(&mut self, other: &MetricsAccumulator) {
        self.runs.extend_from_slice(&other.runs);
    }

    /// Number of labelled pixels collected.
    pub fn len(&self) -> usize {
        self.runs.iter().map(|run| run.count as usize).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// The metrics over everything pushed so far.
    pub fn finish(&self) -> BinaryMetrics {
        let positives = self.runs.iter().filter(|r| r.positive).map(|r| u64::from(r.count)).sum::<u64>();
        let total = self.len() as u64;
        let negatives = total - positives;
        let mut confusion = Confusion::default();
        for run in &self.runs {
            confusion.add_many(run.score >= DECISION_THRESHOLD, run.positive, u64::from(run.count));
        }
        let (auroc, alpha) = self.roc(positives, negatives);
        let reliability = self.reliability();
        let ece = (total > 0).then(|| {
            reliability
                .iter()
                .filter_map(|b| Some(b.pixels as f64 / total as f64 * (b.mean_score? - b.traversable_share?).abs()))
                .sum()
        });
        BinaryMetrics {
            auroc,
            alpha,
            beta: alpha.map(|a| (0.5 - a).abs()),
            precision: confusion.precision(),
            recall: confusion.recall(),
            f1: confusion.f1(),
            iou: confusion.iou(),
            iou_not_traversable: confusion.iou_not_traversable(),
            miou: confusion.miou(),
            recall_not_traversable: confusion.recall_not_traversable(),
            positives,
            negatives,
            ece,
            reliability,
        }
    }

    /// The pixels binned by score, scores clamped into [0, 1].
    fn reliability(&self) -> Vec<ReliabilityBin> {
        let mut sums = [(0u64, 0.0f64, 0u64); RELIABILITY_BINS]; // (pixels, Σ score, traversable)
        for run in &self.runs {
            let score = f64::from(run.score).clamp(0.0, 1.0);
            let bin = ((score * RELIABILITY_BINS as f64) as usize).min(RELIABILITY_BINS - 1);
            let count = u64::from(run.count);
            sums[bin].0 += count;
            // Added once per pixel, in order, as the sum over the pixels was.
            for _ in 0..count {
                sums[bin].1 += score;
            }
            sums[bin].2 += if run.positive { count } else { 0 };
        }
        sums.iter()
            .enumerate()
            .map(|(i, &(pixels, score, traversable))| {
                let share = |x: f64| (pixels > 0).then(|| x / pixels as f64);
                ReliabilityBin {
                    lower: i as f64 / RELIABILITY_BINS as f64,
                    upper: (i + 1) as f64 / RELIABILITY_BINS as f64,
                    pixels,
                    mean_score: share(score),
                    traversable_share: share(traversable as f64),
                }
            })
            .collect()
    }

    /// Exact AUROC (ties count one half, the trapezoid rule over tied groups) and α.
    fn roc(&self, positives: u64, negatives: u64) -> (Option<f64>, Option<f64>) {
        if positives == 0 || negatives == 0 {
            return (None, None);
        }
        let mut sorted = self.runs.clone();
        sorted.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
        let (p, n) = (positives as f64, negatives as f64);
        let (mut tp, mut fp) = (0u64, 0u64);
        let mut area = 0.0f64;
        let mut best: Option<(f64, f64)> = None; // (distance, threshold)
        let mut i = 0;
        while i < sorted.len() {
            let score = sorted[i].score;
            let (tp_before, fp_before) = (tp, fp);
            while i < sorted.len() && sorted[i].score == score {
                if sorted[i].positive {
                    tp += u64::from(sorted[i].count);
                } else {
                    fp += u64::from(sorted[i].count);
                }
                i += 1;
            }
            area += (fp - fp_before) as f64 * (tp + tp_before) as f64 / 2.0;
            let (fpr, tpr) = (fp as f64 / n, tp as f64 / p);
            let distance = fpr.hypot(1.0 - tpr);
            // Strictly smaller: among equally near points the highest threshold wins.
            if best.is_none_or(|(d, _)| distance < d) {
                best = Some((distance, f64::from(score)));
            }
        }
        (Some(area / (p * n)), best.map(|(_, t)| t))
    }
}

/// Metrics of a single frame or set of pixels.
pub fn binary_metrics(scores: &[f32], labels: &[Label]) -> Result<BinaryMetrics> {
    let mut acc = MetricsAccumulator::new();
    acc.push(scores, labels)?;
    Ok(acc.finish())
}

/// The continual protocol (the paper's scene-by-scene evaluation): after the last train frame of each scene (a stage), every
/// scene's test frames are scored. Row `j` of each matrix is measured after stage `j`,
/// column `i` is scene `scenes[i]`; the last row is the final evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContinualMetrics {
    /// The scene whose last train frame ends each stage, in stream order.
    pub stages: Vec<String>,
    /// The stream position (train frames seen) at the end of each stage.
    pub after_train_frames: Vec<usize>,
    /// The scenes scored, in the walk's order.
    pub scenes: Vec<String>,
    pub auroc: Vec<Vec<Option<f64>>>,
    pub f1: Vec<Vec<Option<f64>>>,
    pub iou: Vec<Vec<Option<f64>>>,
    /// Mean over scenes of the final IoU.
    pub average_final_iou: Option<f64>,
    /// Mean over every scene but the last stage's of the drop from its best IoU (from
    /// its own stage on, before the last) to its final IoU (Chaudhry et al. 2018).
    pub forgetting_iou: Option<f64>,
    /// Mean over the same scenes of final IoU minus the IoU right after their own stage
    /// (Lopez-Paz & Ranzato 2017); negative is forgetting.
    pub backward_transfer_iou: Option<f64>,
    /// The scenes the stream comes back to (a stage of their own more than once).
    #[serde(default)]
    pub revisits: Vec<Revisit>,
}

/// A scene the stream returns to: its IoU after its first visit, at its lowest and just
/// before it comes back, and after the return. What was forgotten between the visits is
/// `after_first_visit − before_return`; the final IoU hides it, since the return relearns.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Revisit {
    pub scene: String,
    /// The stages (indices into `stages`) that are its visits.
    pub visits: Vec<usize>,
    pub after_first_visit: Option<f64>,
    /// The lowest IoU from its first visit up to the stage before its next visit.
    pub lowest_between: Option<f64>,
    /// At the stage before its next visit.
    pub before_return: Option<f64>,
    /// After its last visit.
    pub after_return: Option<f64>,
}

impl ContinualMetrics {
    /// Assembles the report from one row of per-scene metrics per stage.
    pub fn new(
        stages: Vec<String>,
        after_train_frames: Vec<usize>,
        scenes: Vec<String>,
        rows: &[Vec<BinaryMetrics>],
    ) -> Self {
        let matrix = |f: fn(&BinaryMetrics) -> Option<f64>| -> Vec<Vec<Option<f64>>> {
            rows.iter().map(|row| row.iter().map(f).collect()).collect()
        };
        let iou = matrix(|m| m.iou);
        let mean = |values: Vec<f64>| (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64);
        let last = iou.len().checked_sub(1);
        let average_final_iou = last.and_then(|t| mean(iou[t].iter().flatten().copied().collect()));
        let (mut drops, mut transfers) = (Vec::new(), Vec::new());
        if let Some(t) = last {
            for (i, scene) in scenes.iter().enumerate() {
                let Some(own) = stages.iter().position(|s| s == scene).filter(|&own| own < t) else {
                    continue;
                };
                let (Some(learned), Some(final_iou)) = (iou[own][i], iou[t][i]) else {
                    continue;
                };
                let best = (own..t).filter_map(|j| iou[j][i]).fold(learned, f64::max);
                drops.push(best - final_iou);
                transfers.push(final_iou - learned);
            }
        }
        let revisits = scenes
            .iter()
            .enumerate()
            .filter_map(|(i, scene)| {
                let visits: Vec<usize> = (0..stages.len()).filter(|&j| &stages[j] == scene && j < iou.len()).collect();
                let (&first, &second) = (visits.first()?, visits.get(1)?);
                let between: Vec<f64> = (first..second).filter_map(|j| iou[j][i]).collect();
                Some(Revisit {
                    scene: scene.clone(),
                    after_first_visit: iou[first][i],
                    lowest_between: between.iter().copied().reduce(f64::min),
                    before_return: iou[second - 1][i],
                    after_return: visits.last().and_then(|&j| iou[j][i]),
                    visits,
                })
            })
            .collect();
        Self {
            revisits,
            auroc: matrix(|m| m.auroc),
            f1: matrix(|m| m.f1),
            iou,
            stages,
            after_train_frames,
            scenes,
            average_final_iou,
            forgetting_iou: mean(drops),
            backward_transfer_iou: mean(transfers),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_iou(iou: f64) -> BinaryMetrics {
        BinaryMetrics {
            auroc: Some(0.9),
            alpha: None,
            beta: None,
            precision: None,
            recall: None,
            f1: None,
            iou: Some(iou),
            iou_not_traversable: None,
            miou: None,
            recall_not_traversable: None,
            positives: 1,
            negatives: 1,
            ece: None,
            reliability: Vec::new(),
        }
    }

    #[test]
    fn an_image_s_best_threshold_finds_the_split_a_fixed_one_misses() {
        use Label::{NotTraversable as N, Traversable as T, Unknown as U};
        // The gravel road's shape (docs/experiments/033): sky at 0.02, the rock beside the
        // path at 0.7, the path at 0.85–0.9; at 0.5 the rock is called traversable.
        let scores = [0.02, 0.02, 0.7, 0.7, 0.85, 0.9, 0.9, 0.3];
        let labels = [N, N, N, N, T, T, T, U];
        let at_half = binary_metrics(&scores, &labels).unwrap();
        assert_eq!(at_half.iou, Some(0.6));
        let (threshold, counts) = best_image_threshold(&scores, &labels).unwrap().unwrap();
        assert!((0.701..=0.85).contains(&threshold), "{threshold}");
        assert_eq!(counts, Confusion { true_positive: 3, false_positive: 0, false_negative: 0, true_negative: 4 });
        assert_eq!(counts.miou(), Some(1.0));
        // Where the truth is one class, the best split calls everything that class.
        let (_, counts) = best_image_threshold(&[0.1, 0.6], &[T, T]).unwrap().unwrap();
        assert_eq!((counts.true_positive, counts.false_negative), (2, 0));
        let (threshold, counts) = best_image_threshold(&[0.1, 1.0], &[N, N]).unwrap().unwrap();
        assert!(threshold > 1.0 && counts.true_negative == 2, "{threshold}");
        assert_eq!(best_image_threshold(&[0.5], &[U]).unwrap(), None);
        assert!(best_image_threshold(&[0.5], &[T, T]).is_err());
        assert!(best_image_threshold(&[f32::NAN], &[T]).is_err());
    }

    #[test]
    fn calibration_error_is_the_pixel_weighted_gap_of_each_bin() {
        use Label::{NotTraversable as N, Traversable as T};
        // Bin [0.9, 1]: four pixels at 0.95, three traversable (share 0.75, gap 0.2).
        // Bin [0.1, 0.2): four pixels at 0.15, none traversable (gap 0.15).
        let scores = [0.95, 0.95, 0.95, 0.95, 0.15, 0.15, 0.15, 0.15];
        let labels = [T, T, T, N, N, N, N, N];
        let m = binary_metrics(&scores, &labels).unwrap();
        let ece = m.ece.unwrap();
        assert!((ece - (0.5 * 0.2 + 0.5 * 0.15)).abs() < 1e-6, "{ece}");
        assert_eq!(m.reliability.len(), RELIABILITY_BINS);
        assert_eq!(m.reliability.iter().map(|b| b.pixels).sum::<u64>(), 8);
        let top = &m.reliability[9];
        assert_eq!((top.pixels, top.traversable_share), (4, Some(0.75)));
        assert!(m.reliability[5].mean_score.is_none(), "an empty bin has no mean");
        // Perfectly calibrated: scores 0 and 1 that are always right.
        let m = binary_metrics(&[1.0, 1.0, 0.0], &[T, T, N]).unwrap();
        assert_eq!(m.ece, Some(0.0));
        // A metrics.json written before calibration existed still reads.
        let mut old = serde_json::to_value(with_iou(0.5)).unwrap();
        old.as_object_mut().unwrap().retain(|k, _| k != "ece" && k != "reliability");
        let read: BinaryMetrics = serde_json::from_value(old).unwrap();
        assert_eq!(read.ece, None);
    }

    #[test]
    fn forgetting_and_backward_transfer_follow_their_definitions() {
        // Three stages a, b, c; columns a, b, c.
        let rows: Vec<Vec<BinaryMetrics>> = [[0.8, 0.1, 0.0], [0.6, 0.9, 0.2], [0.7, 0.5, 0.95]]
            .iter()
            .map(|row| row.iter().map(|&v| with_iou(v)).collect())
            .collect();
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let report = ContinualMetrics::new(names(&["a", "b", "c"]), vec![3, 6, 9], names(&["a", "b", "c"]), &rows);
        // a: best 0.8 (stage a), final 0.7 → drop 0.1, transfer −0.1;
        // b: best 0.9, final 0.5 → drop 0.4, transfer −0.4; c is the last stage.
        let close = |got: Option<f64>, want: f64| got.is_some_and(|g| (g - want).abs() < 1e-12);
        assert!(close(report.forgetting_iou, 0.25), "{:?}", report.forgetting_iou);
        assert!(close(report.backward_transfer_iou, -0.25), "{:?}", report.backward_transfer_iou);
        assert!(close(report.average_final_iou, (0.7 + 0.5 + 0.95) / 3.0));
        assert_eq!(report.auroc[1][2], Some(0.9));
    }

    #[test]
    fn a_scene_scored_before_its_stage_does_not_count_as_forgetting() {
        // Column b was high before b was learned (stage 0); only from its own stage on counts.
        let rows: Vec<Vec<BinaryMetrics>> =
            [[0.9, 0.95], [0.9, 0.6], [0.9, 0.6]].iter().map(|r| r.iter().map(|&v| with_iou(v)).collect()).collect();
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let report = ContinualMetrics::new(names(&["a", "b", "c"]), vec![1, 2, 3], names(&["a", "b"]), &rows);
        assert_eq!(report.forgetting_iou, Some(0.0));
    }

    #[test]
    fn a_returning_scene_reports_what_was_forgotten_between_its_visits() {
        // Stages a, b, c, a: a falls to 0.3 while b and c are learned, and is relearned.
        let rows: Vec<Vec<BinaryMetrics>> = [[0.8, 0.1, 0.0], [0.5, 0.9, 0.2], [0.3, 0.6, 0.9], [0.85, 0.6, 0.8]]
            .iter()
            .map(|row| row.iter().map(|&v| with_iou(v)).collect())
            .collect();
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let report =
            ContinualMetrics::new(names(&["a", "b", "c", "a"]), vec![3, 6, 9, 12], names(&["a", "b", "c"]), &rows);
        assert_eq!(report.revisits.len(), 1);
        let a = &report.revisits[0];
        assert_eq!((a.scene.as_str(), a.visits.clone()), ("a", vec![0, 3]));
        assert_eq!(
            (a.after_first_visit, a.lowest_between, a.before_return, a.after_return),
            (Some(0.8), Some(0.3), Some(0.3), Some(0.85))
        );
        // The final row is after the return, so a's drop from its best (0.8) to its final
        // (0.85) is −0.05: the final-row definition hides the fall to 0.3.
        let close = |got: Option<f64>, want: f64| got.is_some_and(|g| (g - want).abs() < 1e-12);
        assert!(close(report.forgetting_iou, (-0.05 + 0.3 + 0.1) / 3.0), "{:?}", report.forgetting_iou);
    }

    use Label::{NotTraversable as N, Traversable as T, Unknown as U};

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-12)
    }

    #[test]
    fn hand_worked_example() {
        // Positive pairs ranked correctly: (0.9 > 0.8), (0.9 > 0.6), (0.7 > 0.6): 3 of 4.
        let m = binary_metrics(&[0.9, 0.8, 0.7, 0.6, 0.1], &[T, N, T, N, U]).unwrap();
        assert!(close(m.auroc, 0.75));
        // ROC points: t=0.9 (0, ½) d=½; t=0.8 (½, ½) d≈0.71; t=0.7 (½, 1) d=½; t=0.6 (1, 1).
        // The first of the two nearest (the highest threshold) is kept.
        assert!(close(m.alpha, f64::from(0.9f32)));
        assert!(close(m.beta, f64::from(0.9f32) - 0.5));
        // At 0.5 everything labelled is positive: TP 2, FP 2, FN 0.
        assert!(close(m.precision, 0.5));
        assert!(close(m.recall, 1.0));
        assert!(close(m.f1, 2.0 / 3.0));
        assert!(close(m.iou, 0.5));
        // ... so the other class is lost: TN 0, its IoU and recall 0, the mean ¼.
        assert!(close(m.iou_not_traversable, 0.0));
        assert!(close(m.recall_not_traversable, 0.0));
        assert!(close(m.miou, 0.25));
        assert_eq!((m.positives, m.negatives), (2, 2));
    }

    #[test]
    fn both_classes_count_in_the_mean_iou() {
        // TP 2 (0.9, 0.7), FN 1 (0.3), TN 2 (0.2, 0.1), FP 1 (0.6).
        let m = binary_metrics(&[0.9, 0.7, 0.3, 0.2, 0.1, 0.6], &[T, T, T, N, N, N]).unwrap();
        assert!(close(m.iou, 2.0 / 4.0));
        assert!(close(m.iou_not_traversable, 2.0 / 4.0));
        assert!(close(m.miou, 0.5));
        assert!(close(m.recall, 2.0 / 3.0));
        assert!(close(m.recall_not_traversable, 2.0 / 3.0));
        // A frame with no non-traversable pixel and none predicted: the mean is the
        // traversable class's alone.
        let m = binary_metrics(&[0.9, 0.8], &[T, T]).unwrap();
        assert_eq!((m.iou_not_traversable, m.miou), (None, Some(1.0)));
    }

    #[test]
    fn the_constant_maps_are_the_floors() {
        // 3 traversable, 1 not: everything traversable scores IoU ¾ but mIoU ⅜.
        let all = Confusion::everything_traversable(3, 1);
        assert!(close(all.iou(), 0.75) && close(all.iou_not_traversable(), 0.0) && close(all.miou(), 0.375));
        assert!(close(all.recall(), 1.0) && close(all.recall_not_traversable(), 0.0));
        let none = Confusion::nothing_traversable(3, 1);
        assert!(close(none.iou(), 0.0) && close(none.iou_not_traversable(), 0.25) && close(none.miou(), 0.125));
        // The same as scoring the pixels with constant maps.
        let labels = [T, T, T, N];
        let scored = binary_metrics(&[1.0; 4], &labels).unwrap();
        assert_eq!((scored.iou, scored.miou), (all.iou(), all.miou()));
        let scored = binary_metrics(&[0.0; 4], &labels).unwrap();
        assert_eq!((scored.iou, scored.miou), (none.iou(), none.miou()));
    }

    #[test]
    fn ties_count_one_half() {
        let m = binary_metrics(&[0.5, 0.5], &[T, N]).unwrap();
        assert!(close(m.auroc, 0.5));
        let m = binary_metrics(&[0.3, 0.3, 0.3, 0.9], &[T, N, N, T]).unwrap();
        // Pairs: 0.9 beats both negatives (2), 0.3 ties both (2 × ½): 3 of 4.
        assert!(close(m.auroc, 0.75));
    }

    #[test]
    fn perfect_and_inverted_rankings() {
        let perfect = binary_metrics(&[0.9, 0.8, 0.2, 0.1], &[T, T, N, N]).unwrap();
        assert!(close(perfect.auroc, 1.0));
        assert!(close(perfect.alpha, f64::from(0.8f32)));
        assert!(close(perfect.iou, 1.0));
        let inverted = binary_metrics(&[0.1, 0.2, 0.8, 0.9], &[T, T, N, N]).unwrap();
        assert!(close(inverted.auroc, 0.0));
        assert!(close(inverted.iou, 0.0));
        assert!(close(inverted.precision, 0.0));
    }

    #[test]
    fn undefined_values_are_none() {
        let m = binary_metrics(&[0.2, 0.3], &[N, N]).unwrap();
        assert_eq!(m.auroc, None);
        assert_eq!(m.precision, None);
        assert_eq!(m.recall, None);
        assert_eq!(m.iou, None);
        let empty = binary_metrics(&[0.2], &[U]).unwrap();
        assert_eq!(empty.positives + empty.negatives, 0);
    }

    #[test]
    fn pooled_frames_equal_one_big_frame() {
        let mut acc = MetricsAccumulator::new();
        acc.push(&[0.9, 0.8], &[T, N]).unwrap();
        acc.push(&[0.7, 0.6, 0.1], &[T, N, U]).unwrap();
        assert_eq!(acc.finish(), binary_metrics(&[0.9, 0.8, 0.7, 0.6, 0.1], &[T, N, T, N, U]).unwrap());
    }

    #[test]
    fn runs_of_equal_pixels_score_what_the_pixels_one_by_one_do() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        // Few distinct scores (−0 and 0 among them) in runs of random length, as a mask
        // or a segment-averaged map gives, and some pixels of unknown truth.
        let levels = [0.0f32, -0.0, 0.05, 0.5, 0.73, 1.0];
        let (mut scores, mut labels) = (Vec::new(), Vec::new());
        while scores.len() < 5000 {
            let (score, label) = (levels[rng.random_range(0..levels.len())], [T, N, U][rng.random_range(0..3)]);
            let length = rng.random_range(1..40);
            scores.extend(std::iter::repeat_n(score, length));
            labels.extend(std::iter::repeat_n(label, length));
        }
        let mut acc = MetricsAccumulator::new();
        acc.push(&scores[..3000], &labels[..3000]).unwrap();
        acc.push(&scores[3000..], &labels[3000..]).unwrap();
        assert!(acc.runs.len() * 10 < acc.len(), "{} runs for {} pixels", acc.runs.len(), acc.len());
        let m = acc.finish();

        let labelled: Vec<(f32, bool)> =
            scores.iter().zip(&labels).filter(|(_, l)| **l != U).map(|(&s, l)| (s, *l == T)).collect();
        let positives: Vec<f32> = labelled.iter().filter(|p| p.1).map(|p| p.0).collect();
        let negatives: Vec<f32> = labelled.iter().filter(|p| !p.1).map(|p| p.0).collect();
        assert_eq!((m.positives, m.negatives), (positives.len() as u64, negatives.len() as u64));
        // AUROC by its definition: P(positive > negative) + ½ P(tie), over every pair.
        let wins: f64 = positives
            .iter()
            .flat_map(|p| {
                negatives.iter().map(move |n| {
                    if p > n {
                        1.0
                    } else if p == n {
                        0.5
                    } else {
                        0.0
                    }
                })
            })
            .sum();
        let auroc = wins / (positives.len() * negatives.len()) as f64;
        assert!((m.auroc.unwrap() - auroc).abs() < 1e-12, "{:?} against {auroc}", m.auroc);
        let called = labelled.iter().filter(|p| p.0 >= DECISION_THRESHOLD).count() as u64;
        let hits = labelled.iter().filter(|p| p.0 >= DECISION_THRESHOLD && p.1).count() as f64;
        assert_eq!(m.precision, Some(hits / called as f64));
        // Each bin's mean: its pixels' scores summed one by one, in order, bit for bit.
        for bin in &m.reliability {
            let inside: Vec<f64> = labelled
                .iter()
                .map(|p| f64::from(p.0).clamp(0.0, 1.0))
                .filter(|&s| {
                    ((s * RELIABILITY_BINS as f64) as usize).min(RELIABILITY_BINS - 1) as f64 / RELIABILITY_BINS as f64
                        == bin.lower
                })
                .collect();
            assert_eq!(bin.pixels, inside.len() as u64);
            let sum = inside.iter().fold(0.0f64, |sum, &s| sum + s);
            assert_eq!(bin.mean_score, (!inside.is_empty()).then(|| sum / inside.len() as f64));
        }
        // A checkpoint's bytes are one record per pixel, and read back to the same figures.
        let bytes = acc.to_bytes();
        assert_eq!(bytes.len(), labelled.len() * 5);
        let read = MetricsAccumulator::from_bytes(&bytes).unwrap();
        assert_eq!(read.finish(), m);
        assert_eq!(read.to_bytes(), bytes);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(binary_metrics(&[0.1], &[T, N]).is_err());
        assert!(binary_metrics(&[f32::NAN, 0.1], &[T, N]).is_err());
    }
}

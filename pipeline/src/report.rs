//! What a run measured, as written to `metrics.json` and printed at the end.

use std::fmt::Write as _;
use std::path::Path;

use imost_core::metrics::{BinaryMetrics, Confusion, ContinualMetrics};
use imost_core::{ClusterSummary, Error, Label, Result};

/// Metrics on the test frames of one scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneMetrics {
    pub scene: String,
    pub test_frames: usize,
    pub metrics: BinaryMetrics,
}

/// The stored nodes and clusters at the end of the stream.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MemoryReport {
    pub nodes: usize,
    pub bytes: usize,
    pub clusters: Vec<ClusterSummary>,
}

/// Counters and timing of the online loop.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StreamReport {
    pub train_frames: usize,
    /// Frames whose annotation had too few traversable pixels to become a node.
    pub frames_without_supervision: usize,
    pub nodes_offered: usize,
    pub learner_steps: usize,
    /// Loss of the last learner step, if any ran.
    pub final_loss: Option<f32>,
    /// Wall time of the whole online loop (all stages), seconds.
    pub seconds: f64,
    pub frames_per_second: f64,
    /// Busy seconds per stage. Feature extraction and annotation of the next frames run
    /// beside the learner on the current one, so these can add up to more than `seconds`.
    #[serde(default)]
    pub stage_seconds: StageSeconds,
    /// Frames annotated before the robot had walked `online.d_max_m` past them (by
    /// `online.supervision_timeout_s` or `online.max_waiting_frames`).
    #[serde(default)]
    pub supervised_early: usize,
    /// Frames whose supervision a live session dropped because its learner was behind
    /// (0 on a walk, where the loop waits instead).
    #[serde(default)]
    pub supervision_dropped: usize,
}

/// Busy time of each stage of the online loop, summed over the stream.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageSeconds {
    /// Image decoding and dense features.
    pub extract: f64,
    /// Footprint projection and the annotator's mask.
    pub annotate: f64,
    /// Node statistics, memory insertion and the learner's steps.
    pub learn: f64,
}

impl RunReport {
    /// Zeroes every wall-clock figure, leaving what must be identical across runs of
    /// the same config, seed and walk.
    pub fn without_timing(mut self) -> Self {
        self.stream.seconds = 0.0;
        self.stream.frames_per_second = 0.0;
        self.stream.stage_seconds = StageSeconds::default();
        self
    }
}

/// The annotator's masks against ground truth on one scene's train frames, as pixel
/// counts at the mask's own boundary (traversable or not): the per-scene-type
/// annotation quality a multi-material ground needs to be judged by.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AnnotationCounts {
    pub scene: String,
    #[serde(flatten)]
    pub counts: Confusion,
}

impl AnnotationCounts {
    /// Counts `mask` (traversable or not) against `truth`; pixels of unknown truth are skipped.
    pub fn add(&mut self, mask: &[Label], truth: &[Label]) {
        for (m, t) in mask.iter().zip(truth) {
            if *t != Label::Unknown {
                self.counts.add(*m == Label::Traversable, *t == Label::Traversable);
            }
        }
    }

    pub fn iou(&self) -> Option<f64> {
        self.counts.iou()
    }

    pub fn precision(&self) -> Option<f64> {
        self.counts.precision()
    }

    pub fn recall(&self) -> Option<f64> {
        self.counts.recall()
    }
}

/// The self-check of a walk without labelled test frames: the held-out stretches'
/// footprints against the learner's prediction there, per scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SelfCheck {
    /// Every `holdout_every`-th stretch of `holdout_frames` train frames was held out.
    pub holdout_every: usize,
    pub holdout_frames: usize,
    pub per_scene: Vec<SelfCheckScene>,
}

/// One scene's held-out frames.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SelfCheckScene {
    pub scene: String,
    pub held_out_frames: usize,
    /// Pixels of the footprint swath in them: the ground the robot's feet went over next.
    pub footprint_pixels: usize,
    /// Share of those pixels predicted traversable (score ≥ 0.5): what the robot walked
    /// on, recognised without having learnt from these frames.
    pub footprints_predicted_traversable: Option<f64>,
    /// Mean over the frames of the share of the image predicted traversable.
    pub image_predicted_traversable: Option<f64>,
}

/// Everything one `imost run` measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunReport {
    pub config: String,
    pub walk: String,
    pub seed: u64,
    /// Over every labelled pixel of every test frame.
    pub overall: BinaryMetrics,
    /// Per scene, in the walk's order.
    pub per_scene: Vec<SceneMetrics>,
    /// The annotator's masks against ground truth on the train frames that have it
    /// (traversable = 1, anything else = 0).
    pub annotation: Option<BinaryMetrics>,
    /// The same per scene, in stream order.
    #[serde(default)]
    pub annotation_per_scene: Vec<AnnotationCounts>,
    pub memory: MemoryReport,
    pub stream: StreamReport,
    /// The accuracy matrix and its summaries, when `eval.continual` is on and the walk
    /// has test frames.
    pub continual: Option<ContinualMetrics>,
    /// The self-check, when the walk has no labelled test frames.
    #[serde(default)]
    pub self_check: Option<SelfCheck>,
    /// The confidence map on the test frames, when the walk has them.
    #[serde(default)]
    pub confidence: Option<ConfidenceReport>,
    /// What the run makes of what no train frame showed, when the walk has probe frames.
    #[serde(default)]
    pub unknown: Option<UnknownReport>,
    /// One-class views of the test frames, when the walk has them.
    #[serde(default)]
    pub one_class: Option<OneClassReport>,
    /// Each test frame at its own best threshold, when the walk has test frames.
    #[serde(default)]
    pub threshold_ceiling: Option<ThresholdCeiling>,
    /// The `--look-at` pictures, in the order given.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub look_at: Vec<LookAtReport>,
}

/// Each test frame of the reported map at the threshold that gives it its highest
/// `miou`, read with its own truth ([`imost_core::metrics::best_image_threshold`]): how
/// far the map's ranking lets any rule that picks a threshold per image go
/// (docs/experiments/033). A ceiling read from the test masks, never a choice.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ThresholdCeiling {
    /// Over every labelled pixel of every test frame.
    pub overall: Confusion,
    /// Per scene, in the walk's order.
    pub per_scene: Vec<SceneCeiling>,
}

/// One scene's test frames, each at its own best threshold.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneCeiling {
    pub scene: String,
    pub counts: Confusion,
    /// The mean of its frames' best thresholds (at most 1), on the reported map.
    pub mean_threshold: Option<f64>,
}

impl ThresholdCeiling {
    /// Mean over scenes of the traversable class's IoU: the average final IoU's ceiling.
    pub fn average_iou(&self) -> Option<f64> {
        let ious: Vec<f64> = self.per_scene.iter().filter_map(|s| s.counts.iou()).collect();
        (!ious.is_empty()).then(|| ious.iter().sum::<f64>() / ious.len() as f64)
    }
}

/// One-class views (ledger 027): bands of the test frames whose truth is one class alone,
/// at least a quarter of the frame high, cut out and predicted as images of their own (a
/// camera tilted to the ground, or facing a wall).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OneClassReport {
    /// The bands at the frames' bottoms that hold traversable ground alone.
    pub ground: OneClassShare,
    /// The bands at the frames' tops that hold nothing traversable.
    pub obstacles: OneClassShare,
}

/// One kind of one-class view.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OneClassShare {
    pub views: usize,
    pub pixels: u64,
    /// The share of their pixels the reported map calls their own class; `None` without
    /// views. Read beside the test frames' mIoU: calling everything one class scores 1
    /// on one kind of view and 0 on the other.
    pub called_right: Option<f64>,
}

/// One unlabelled `--look-at` picture as the trained run sees it (drawn in
/// `look-at/<image>.png`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LookAtReport {
    /// The overlay's name: the file stem.
    pub image: String,
    /// Share of pixels the reported map calls traversable (score ≥ 0.5).
    pub called_traversable: f64,
    pub mean_traversability: f64,
    /// Mean confidence, when the memory calibrated one.
    pub mean_confidence: Option<f64>,
}

/// The probe frames (split `probe`): of the pixels whose material no train frame showed
/// and that are not traversable, the share each map calls traversable (score ≥ 0.5);
/// lower is better. Split by whether the walk visits the probe's scene at all.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UnknownReport {
    pub frames: usize,
    /// Never-seen, non-traversable pixels in probes of scenes the walk visits.
    pub pixels_in_visited_scenes: u64,
    /// The same in probes of scenes no train frame visits.
    pub pixels_in_unvisited_scenes: u64,
    /// Whether the run reports the gated map.
    pub gate: bool,
    /// The learner's (refined) traversability.
    pub ungated: UnknownShares,
    /// The (refined) traversability × confidence, when there is a calibration.
    pub gated: Option<UnknownShares>,
    /// Mean confidence over those pixels.
    pub mean_confidence: Option<f64>,
    /// Each map against ground truth on every labelled probe pixel.
    pub ungated_metrics: BinaryMetrics,
    pub gated_metrics: Option<BinaryMetrics>,
}

/// Shares of never-seen, non-traversable pixels called traversable; `None` where there
/// were none.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UnknownShares {
    pub all: Option<f64>,
    pub visited_scenes: Option<f64>,
    pub unvisited_scenes: Option<f64>,
}

impl UnknownReport {
    /// The shares of the map the run reports.
    pub fn reported(&self) -> &UnknownShares {
        match &self.gated {
            Some(gated) if self.gate => gated,
            _ => &self.ungated,
        }
    }

    /// The probe metrics of the map the run reports.
    pub fn reported_metrics(&self) -> &BinaryMetrics {
        match &self.gated_metrics {
            Some(gated) if self.gate => gated,
            _ => &self.ungated_metrics,
        }
    }
}

/// The confidence map from the reconstruction error on the test frames (see
/// [`imost_core::confidence`]): its calibration, how confident it is on each class and
/// the test metrics of both the learner's traversability and the gated map.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ConfidenceReport {
    pub k: f64,
    /// Where the fall starts, σ above μ.
    #[serde(default)]
    pub start: f64,
    /// Whether the run reports the gated map (`overall`, `per_scene` and the stages).
    pub gate: bool,
    /// μ and σ of r over the memory's traversable pixels at the end of the stream;
    /// `None` when the memory held none, and then there is no confidence map.
    pub calibration: Option<imost_core::confidence::Calibration>,
    /// Mean confidence over test pixels labelled traversable.
    pub mean_on_traversable: Option<f64>,
    /// Mean confidence over test pixels labelled not traversable.
    pub mean_on_not_traversable: Option<f64>,
    /// The learner's (refined) traversability on every test pixel.
    pub ungated: BinaryMetrics,
    /// The (refined) traversability × confidence on every test pixel.
    pub gated: Option<BinaryMetrics>,
}

impl RunReport {
    /// Writes the report as pretty JSON, atomically (temporary file, then rename), so a
    /// crash never leaves a half-written `metrics.json` over a good one.
    pub fn write_json(&self, path: &Path) -> Result<()> {
        write_json_atomically(path, self, "the report")
    }

    /// A plain-text summary: overall and per-scene metrics, the memory, the timing.
    pub fn summary(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "{} on {} (seed {})", self.config, self.walk, self.seed);
        // Both classes side by side: a map that calls everything traversable shows a
        // recall of 1 on ground, 0 elsewhere, and an mIoU of at most one half.
        let _ = writeln!(
            out,
            "{:<16} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
            "test set", "AUROC", "beta", "F1", "prec", "rec T", "rec N", "IoU T", "IoU N", "mIoU"
        );
        let mut row = |name: &str, m: &BinaryMetrics| {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"));
            let _ = writeln!(
                out,
                "{:<16} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
                name,
                f(m.auroc),
                f(m.beta),
                f(m.f1),
                f(m.precision),
                f(m.recall),
                f(m.recall_not_traversable),
                f(m.iou),
                f(m.iou_not_traversable),
                f(m.miou)
            );
        };
        row("all", &self.overall);
        for scene in &self.per_scene {
            row(&scene.scene, &scene.metrics);
        }
        if let Some(annotation) = &self.annotation {
            row("annotation", annotation);
        }
        if self.overall.positives + self.overall.negatives > 0 {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"));
            let (p, n) = (self.overall.positives, self.overall.negatives);
            let (all, none) = (Confusion::everything_traversable(p, n), Confusion::nothing_traversable(p, n));
            let _ = writeln!(
                out,
                "floors on these pixels: everything traversable IoU {}, mIoU {}; nothing traversable mIoU {}",
                f(all.iou()),
                f(all.miou()),
                f(none.miou())
            );
        }
        if let Some(confidence) = &self.confidence {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"));
            let gated = confidence.gated.as_ref();
            let _ = writeln!(
                out,
                "confidence (k {}{}): {} on ground, {} elsewhere; ECE {}; gated map IoU {}, ECE {}",
                confidence.k,
                if confidence.gate { ", gating" } else { "" },
                f(confidence.mean_on_traversable),
                f(confidence.mean_on_not_traversable),
                f(confidence.ungated.ece),
                f(gated.and_then(|g| g.iou)),
                f(gated.and_then(|g| g.ece))
            );
        }
        if let Some(unknown) = &self.unknown {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"));
            let shares = |s: &UnknownShares| {
                format!("{} (in visited scenes {}, unvisited {})", f(s.all), f(s.visited_scenes), f(s.unvisited_scenes))
            };
            let _ = writeln!(
                out,
                "never seen ({} probe frames, {} px not traversable): called traversable {}; gated {}",
                unknown.frames,
                unknown.pixels_in_visited_scenes + unknown.pixels_in_unvisited_scenes,
                shares(&unknown.ungated),
                unknown.gated.as_ref().map_or_else(|| "-".to_owned(), shares)
            );
        }
        if let Some(one_class) = &self.one_class {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"));
            let _ = writeln!(
                out,
                "one-class views: ground alone ({} views) called traversable {}; obstacles alone ({} views) called not traversable {}",
                one_class.ground.views,
                f(one_class.ground.called_right),
                one_class.obstacles.views,
                f(one_class.obstacles.called_right)
            );
        }
        if let Some(ceiling) = &self.threshold_ceiling {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"));
            let _ = writeln!(
                out,
                "each test frame at its own best threshold (read with its truth, a ceiling): mIoU {}, average IoU over scenes {}",
                f(ceiling.overall.miou()),
                f(ceiling.average_iou())
            );
        }
        if let Some(check) = &self.self_check {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.3}"));
            let _ = writeln!(
                out,
                "self-check (no labelled test frames; every {}th stretch of {} train frames held out):",
                check.holdout_every, check.holdout_frames
            );
            for scene in &check.per_scene {
                let _ = writeln!(
                    out,
                    "  {}: {} held-out frames, {} of {} footprint pixels predicted traversable, {} of each image",
                    scene.scene,
                    scene.held_out_frames,
                    f(scene.footprints_predicted_traversable),
                    scene.footprint_pixels,
                    f(scene.image_predicted_traversable)
                );
            }
        }
        for counts in &self.annotation_per_scene {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"));
            let _ = writeln!(
                out,
                "annotation on {}: IoU {}, precision {}, recall {}",
                counts.scene,
                f(counts.iou()),
                f(counts.precision()),
                f(counts.recall())
            );
        }
        if let Some(continual) = &self.continual {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"));
            let _ = writeln!(out, "IoU after each stage (rows) on each scene (columns):");
            let _ = writeln!(
                out,
                "{:<16} {}",
                "after",
                continual.scenes.iter().map(|s| format!("{:>10.10}", s)).collect::<Vec<_>>().join(" ")
            );
            for (stage, row) in continual.stages.iter().zip(&continual.iou) {
                let cells: Vec<String> = row.iter().map(|v| format!("{:>10}", f(*v))).collect();
                let _ = writeln!(out, "{:<16} {}", stage, cells.join(" "));
            }
            let _ = writeln!(
                out,
                "average final IoU {}, forgetting {}, backward transfer {}",
                f(continual.average_final_iou),
                f(continual.forgetting_iou),
                f(continual.backward_transfer_iou)
            );
            for revisit in &continual.revisits {
                let _ = writeln!(
                    out,
                    "{} comes back: IoU {} after its first visit, {} at its lowest and {} just before it returns, {} after",
                    revisit.scene,
                    f(revisit.after_first_visit),
                    f(revisit.lowest_between),
                    f(revisit.before_return),
                    f(revisit.after_return)
                );
            }
        }
        let _ = writeln!(
            out,
            "memory: {} nodes in {} cluster(s), {:.1} KiB",
            self.memory.nodes,
            self.memory.clusters.len(),
            self.memory.bytes as f64 / 1024.0
        );
        for cluster in &self.memory.clusters {
            let scenes: Vec<String> = cluster.scenes.iter().map(|(s, n)| format!("{s}: {n}")).collect();
            let _ =
                writeln!(out, "  cluster {:>2}: {:>4} nodes ({})", cluster.id, cluster.nodes.len(), scenes.join(", "));
        }
        let _ = writeln!(
            out,
            "stream: {} train frames ({} without supervision), {} learner steps, {:.1} frames/s \
             (busy: extract {:.1} s, annotate {:.1} s, learn {:.1} s)",
            self.stream.train_frames,
            self.stream.frames_without_supervision,
            self.stream.learner_steps,
            self.stream.frames_per_second,
            self.stream.stage_seconds.extract,
            self.stream.stage_seconds.annotate,
            self.stream.stage_seconds.learn,
        );
        out
    }
}

/// `value` as pretty JSON into `path`, atomically ([`write_atomically`]); `what` names it
/// if it cannot be encoded.
pub fn write_json_atomically(path: &Path, value: &impl serde::Serialize, what: &str) -> Result<()> {
    let text =
        serde_json::to_vec_pretty(value).map_err(|e| Error::InvalidInput(format!("cannot encode {what}: {e}")))?;
    write_atomically(path, &text)
}

/// Writes `bytes` to `path` through a temporary file in the same folder, synced and
/// renamed into place.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    // A temporary file of each writer's own, so two writers of one path (tasks of one
    // ablation on a shared file system) never write into each other's.
    static WRITES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let write = WRITES.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let tmp = dir.join(format!(".{name}.{}-{write}.tmp", std::process::id()));
    let mut file = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    file.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
    file.sync_all().map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

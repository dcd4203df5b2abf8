//! What a run measured, as written to `metrics.json` and printed at the end.

use std::fmt::Write as _;
use std::path::Path;

use imost_core::metrics::{BinaryMetrics, ContinualMetrics};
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
    pub true_positive: u64,
    pub false_positive: u64,
    pub false_negative: u64,
    pub true_negative: u64,
}

impl AnnotationCounts {
    /// Counts `mask` (traversable or not) against `truth`; pixels of unknown truth are skipped.
    pub fn add(&mut self, mask: &[Label], truth: &[Label]) {
        for (m, t) in mask.iter().zip(truth) {
            let predicted = *m == Label::Traversable;
            match (predicted, *t) {
                (true, Label::Traversable) => self.true_positive += 1,
                (true, Label::NotTraversable) => self.false_positive += 1,
                (false, Label::Traversable) => self.false_negative += 1,
                (false, Label::NotTraversable) => self.true_negative += 1,
                (_, Label::Unknown) => {}
            }
        }
    }

    fn ratio(numerator: u64, denominator: u64) -> Option<f64> {
        (denominator > 0).then(|| numerator as f64 / denominator as f64)
    }

    pub fn iou(&self) -> Option<f64> {
        Self::ratio(self.true_positive, self.true_positive + self.false_positive + self.false_negative)
    }

    pub fn precision(&self) -> Option<f64> {
        Self::ratio(self.true_positive, self.true_positive + self.false_positive)
    }

    pub fn recall(&self) -> Option<f64> {
        Self::ratio(self.true_positive, self.true_positive + self.false_negative)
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
}

impl RunReport {
    /// Writes the report as pretty JSON, atomically (temporary file, then rename), so a
    /// crash never leaves a half-written `metrics.json` over a good one.
    pub fn write_json(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::InvalidInput(format!("cannot encode the report: {e}")))?;
        write_atomically(path, text.as_bytes())
    }

    /// A plain-text summary: overall and per-scene metrics, the memory, the timing.
    pub fn summary(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "{} on {} (seed {})", self.config, self.walk, self.seed);
        let _ = writeln!(
            out,
            "{:<16} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
            "test set", "AUROC", "beta", "F1", "prec", "recall", "IoU"
        );
        let mut row = |name: &str, m: &BinaryMetrics| {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"));
            let _ = writeln!(
                out,
                "{:<16} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
                name,
                f(m.auroc),
                f(m.beta),
                f(m.f1),
                f(m.precision),
                f(m.recall),
                f(m.iou)
            );
        };
        row("all", &self.overall);
        for scene in &self.per_scene {
            row(&scene.scene, &scene.metrics);
        }
        if let Some(annotation) = &self.annotation {
            row("annotation", annotation);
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

/// Writes `bytes` to `path` through a temporary file in the same folder, synced and
/// renamed into place.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp"));
    let mut file = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    file.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
    file.sync_all().map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

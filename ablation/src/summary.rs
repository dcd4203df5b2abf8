//! The ablation's numbers: mean ± std over runs (seeds, and walks) per variant and sweep
//! point, written as `report.md` (the paper's Table III layout plus the continual
//! columns), CSV and JSON; on several walks also each variant's 95 % interval over walks,
//! its worst walk, and its paired comparison with the reference variant.

use std::fmt::Write as _;
use std::path::Path;

use imost_core::metrics::{BinaryMetrics, Confusion};
use imost_core::walk::Walk;
use imost_core::{Error, Result};

use super::stats::{Interval, Pair, PairedComparison};
use super::{AblationConfig, AblationOptions, FinishedRun};
use imost_pipeline::report::{RunReport, write_atomically};

/// A number every run reports, by column name.
pub struct Metric {
    pub name: &'static str,
    pub header: &'static str,
    /// Printed with this many decimals.
    pub decimals: usize,
    pub value: fn(&RunReport) -> Option<f64>,
}

/// The report's columns, in order.
pub const METRICS: [Metric; 30] = [
    Metric { name: "auroc", header: "AUROC↑", decimals: 4, value: |r| r.overall.auroc },
    Metric { name: "beta", header: "β↓", decimals: 4, value: |r| r.overall.beta },
    Metric { name: "f1", header: "F1↑", decimals: 4, value: |r| r.overall.f1 },
    Metric { name: "precision", header: "Precision↑", decimals: 4, value: |r| r.overall.precision },
    Metric { name: "recall", header: "Recall↑", decimals: 4, value: |r| r.overall.recall },
    Metric { name: "iou", header: "IoU↑", decimals: 4, value: |r| r.overall.iou },
    Metric {
        name: "recall_not_traversable",
        header: "recall ¬trav↑",
        decimals: 4,
        value: |r| r.overall.recall_not_traversable,
    },
    Metric {
        name: "iou_not_traversable", header: "IoU ¬trav↑", decimals: 4, value: |r| r.overall.iou_not_traversable
    },
    Metric { name: "miou", header: "mIoU↑", decimals: 4, value: |r| r.overall.miou },
    Metric { name: "ece", header: "ECE↓", decimals: 4, value: |r| r.overall.ece },
    Metric {
        name: "gated_iou",
        header: "gated IoU↑",
        decimals: 4,
        value: |r| r.confidence.as_ref().and_then(|c| c.gated.as_ref()).and_then(|g| g.iou),
    },
    Metric {
        name: "gated_ece",
        header: "gated ECE↓",
        decimals: 4,
        value: |r| r.confidence.as_ref().and_then(|c| c.gated.as_ref()).and_then(|g| g.ece),
    },
    Metric {
        name: "never_seen_traversable",
        header: "never-seen→trav↓",
        decimals: 4,
        value: |r| r.unknown.as_ref().and_then(|u| u.reported().all),
    },
    Metric {
        name: "never_seen_in_visited",
        header: "… in visited scenes↓",
        decimals: 4,
        value: |r| r.unknown.as_ref().and_then(|u| u.reported().visited_scenes),
    },
    Metric {
        name: "never_seen_in_unvisited",
        header: "… in the unvisited scene↓",
        decimals: 4,
        value: |r| r.unknown.as_ref().and_then(|u| u.reported().unvisited_scenes),
    },
    Metric {
        name: "probe_iou",
        header: "probe IoU↑",
        decimals: 4,
        value: |r| r.unknown.as_ref().and_then(|u| u.reported_metrics().iou),
    },
    Metric {
        name: "gated_never_seen_traversable",
        header: "gated never-seen→trav↓",
        decimals: 4,
        value: |r| r.unknown.as_ref().and_then(|u| u.gated.as_ref()).and_then(|g| g.all),
    },
    Metric {
        name: "ground_alone_traversable",
        header: "ground alone→trav↑",
        decimals: 4,
        value: |r| r.one_class.as_ref().and_then(|o| o.ground.called_right),
    },
    Metric {
        name: "obstacles_alone_not_traversable",
        header: "obstacles alone→¬trav↑",
        decimals: 4,
        value: |r| r.one_class.as_ref().and_then(|o| o.obstacles.called_right),
    },
    Metric {
        name: "threshold_ceiling_miou",
        header: "mIoU, each frame's best threshold",
        decimals: 4,
        value: |r| r.threshold_ceiling.as_ref().and_then(|c| c.overall.miou()),
    },
    Metric {
        name: "threshold_ceiling_average_iou",
        header: "avg IoU, each frame's best threshold",
        decimals: 4,
        value: |r| r.threshold_ceiling.as_ref().and_then(|c| c.average_iou()),
    },
    Metric {
        name: "average_final_iou",
        header: "avg final IoU↑",
        decimals: 4,
        value: |r| r.continual.as_ref().and_then(|c| c.average_final_iou),
    },
    Metric {
        name: "forgetting_iou",
        header: "forgetting↓",
        decimals: 4,
        value: |r| r.continual.as_ref().and_then(|c| c.forgetting_iou),
    },
    Metric {
        name: "backward_transfer_iou",
        header: "BWT↑",
        decimals: 4,
        value: |r| r.continual.as_ref().and_then(|c| c.backward_transfer_iou),
    },
    Metric {
        name: "annotation_iou",
        header: "annotation IoU↑",
        decimals: 4,
        value: |r| r.annotation.as_ref().and_then(|a| a.iou),
    },
    Metric { name: "clusters", header: "clusters", decimals: 1, value: |r| Some(r.memory.clusters.len() as f64) },
    Metric { name: "nodes", header: "nodes", decimals: 1, value: |r| Some(r.memory.nodes as f64) },
    Metric {
        name: "memory_mib",
        header: "memory MiB",
        decimals: 2,
        value: |r| Some(r.memory.bytes as f64 / 1048576.0),
    },
    Metric { name: "frames_per_second", header: "frames/s", decimals: 1, value: |r| Some(r.stream.frames_per_second) },
    Metric { name: "learner_steps", header: "steps", decimals: 0, value: |r| Some(r.stream.learner_steps as f64) },
];

/// Mean and sample standard deviation (n − 1; 0 for one value) of the defined values.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
    /// Runs in which the value was defined.
    pub n: usize,
}

impl MeanStd {
    pub fn of(values: &[f64]) -> Option<Self> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let var = if n > 1 { values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64 } else { 0.0 };
        Some(Self { mean, std: var.sqrt(), n })
    }
}

/// A value per scene, by scene name.
pub type SceneValues = Vec<(String, Option<f64>)>;

/// The metrics reported over walks and compared pair by pair: `miou` and `auroc` are
/// the selection rule's (a default moves on a real `miou` gain without a real AUROC
/// loss), the rest the paper's, the confidence issue's, the one-class views' and the
/// ceiling of a threshold per image (how much of a gap is the decision's).
pub const OVER_WALKS: [&str; 10] = [
    "average_final_iou",
    "miou",
    "auroc",
    "forgetting_iou",
    "iou",
    "annotation_iou",
    "never_seen_traversable",
    "ground_alone_traversable",
    "obstacles_alone_not_traversable",
    "threshold_ceiling_miou",
];

/// The ceiling the report measures every variant against, when the ablation runs it.
pub const ORACLE_LABELS: &str = "oracle-labels";

/// The selection rule every report states in its header.
pub const SELECTION_RULE: &str = "A default moves only when its `miou` gain on the validation family is real \
     by the paired test below and its AUROC does not fall by a real margin; the traversable \
     class's IoU alone rewards calling everything traversable (see the floors).";

/// What the two constant maps score on one walk's test frames: the floors every variant
/// must clear (the same for every run on the walk, since they depend on the labels only).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WalkFloors {
    pub walk: String,
    /// Every pixel called traversable.
    pub everything_traversable: Floor,
    /// No pixel called traversable.
    pub nothing_traversable: Floor,
}

/// One constant map's figures on a walk.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Floor {
    /// Traversable IoU over all test pixels.
    pub iou: Option<f64>,
    /// Mean over scenes of the traversable IoU (the average final IoU's floor).
    pub average_final_iou: Option<f64>,
    /// Mean IoU of both classes over all test pixels.
    pub miou: Option<f64>,
}

impl WalkFloors {
    /// The floors on the walk of `report`, from its test pixel counts.
    pub fn of(report: &RunReport) -> Self {
        let floor = |map: fn(u64, u64) -> Confusion| {
            let overall = map(report.overall.positives, report.overall.negatives);
            let scenes: Vec<f64> =
                report.per_scene.iter().filter_map(|s| map(s.metrics.positives, s.metrics.negatives).iou()).collect();
            Floor { iou: overall.iou(), average_final_iou: MeanStd::of(&scenes).map(|m| m.mean), miou: overall.miou() }
        };
        Self {
            walk: report.walk.clone(),
            everything_traversable: floor(Confusion::everything_traversable),
            nothing_traversable: floor(Confusion::nothing_traversable),
        }
    }
}

/// One variant at one sweep point, over its seeds (and walks).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SummaryRow {
    pub variant: String,
    pub point: String,
    /// The swept key and its value, for a sweep point.
    pub sweep: Option<(String, f64)>,
    pub seeds: Vec<u64>,
    /// (metric name, mean ± std), in [`METRICS`] order.
    pub metrics: Vec<(String, Option<MeanStd>)>,
    /// Scenes (columns) of the accuracy matrix.
    pub scenes: Vec<String>,
    /// Stages (rows) of the accuracy matrix.
    pub stages: Vec<String>,
    /// Mean over seeds of the IoU accuracy matrix (on the first walk).
    pub iou_matrix: Vec<Vec<Option<f64>>>,
    /// On several walks: per [`OVER_WALKS`] metric, the 95 % interval over walks of the
    /// per-walk means over seeds.
    #[serde(default)]
    pub over_walks: Vec<(String, Option<Interval>)>,
    /// On several walks: each walk's mean over seeds of the average final IoU.
    #[serde(default)]
    pub per_walk: Vec<(String, Option<f64>)>,
}

impl SummaryRow {
    pub fn metric(&self, name: &str) -> Option<MeanStd> {
        self.metrics.iter().find(|(n, _)| n == name).and_then(|(_, m)| *m)
    }

    pub fn over_walks(&self, name: &str) -> Option<Interval> {
        self.over_walks.iter().find(|(n, _)| n == name).and_then(|(_, m)| *m)
    }

    /// The walk with the lowest average final IoU.
    pub fn worst_walk(&self) -> Option<(&str, f64)> {
        self.per_walk.iter().filter_map(|(w, v)| v.map(|v| (w.as_str(), v))).min_by(|a, b| a.1.total_cmp(&b.1))
    }
}

fn metric(name: &str) -> Option<&'static Metric> {
    METRICS.iter().find(|m| m.name == name)
}

/// Everything `report.md` and `summary.csv` hold.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    pub ablation: String,
    /// The walk's name, or the walks' names joined.
    pub walk: String,
    /// Every walk the runs were repeated on.
    #[serde(default)]
    pub walks: Vec<String>,
    pub train_frames: usize,
    pub test_frames: usize,
    pub width: u32,
    pub height: u32,
    pub seeds: Vec<u64>,
    /// Runs at once while measuring (frames per second depend on it).
    pub jobs: usize,
    /// The textures a family's walks were made of: `builtin`, or `fetched`.
    #[serde(default = "builtin_textures")]
    pub textures: String,
    pub rows: Vec<SummaryRow>,
    /// Per base variant, the annotation's IoU per scene, pooled over its runs (pixel
    /// counts summed, so a scene that two walks share counts once per pixel).
    #[serde(default)]
    pub annotation_by_scene: Vec<(String, SceneValues)>,
    /// Per base variant, the final traversable IoU per scene type, mean over its runs.
    #[serde(default)]
    pub final_iou_by_scene: Vec<(String, SceneValues)>,
    /// The same for the final mIoU of both classes.
    #[serde(default)]
    pub final_miou_by_scene: Vec<(String, SceneValues)>,
    /// The variant the others are compared with.
    #[serde(default)]
    pub reference: Option<String>,
    /// Every other base variant against the reference, on each [`OVER_WALKS`] metric,
    /// over the runs they share (same walk and seed).
    #[serde(default)]
    pub paired: Vec<PairedComparison>,
    /// Per walk, what calling everything and nothing traversable scores there.
    #[serde(default)]
    pub floors: Vec<WalkFloors>,
}

fn builtin_textures() -> String {
    "builtin".to_owned()
}

impl Summary {
    pub fn new(config: &AblationConfig, walks: &[Walk], runs: &[FinishedRun], options: &AblationOptions) -> Self {
        let walk_names: Vec<String> = walks.iter().map(|w| w.meta.name.clone()).collect();
        let mut rows: Vec<SummaryRow> = Vec::new();
        for run in runs {
            if rows.iter().any(|r| r.variant == run.plan.variant && r.point == run.plan.point) {
                continue;
            }
            let group: Vec<&FinishedRun> =
                runs.iter().filter(|r| r.plan.variant == run.plan.variant && r.plan.point == run.plan.point).collect();
            let metrics = METRICS
                .iter()
                .map(|m| {
                    let values: Vec<f64> = group.iter().filter_map(|r| (m.value)(&r.report)).collect();
                    (m.name.to_owned(), MeanStd::of(&values))
                })
                .collect();
            // Scenes differ between walks: the matrix is the first walk's.
            let continual: Vec<_> =
                group.iter().filter(|r| r.plan.walk == 0).filter_map(|r| r.report.continual.as_ref()).collect();
            let (scenes, stages, iou_matrix) = match continual.first() {
                Some(first) => {
                    let matrix = (0..first.iou.len())
                        .map(|j| {
                            (0..first.scenes.len())
                                .map(|i| {
                                    let values: Vec<f64> = continual
                                        .iter()
                                        .filter_map(|c| c.iou.get(j).and_then(|row| row.get(i)).copied().flatten())
                                        .collect();
                                    MeanStd::of(&values).map(|m| m.mean)
                                })
                                .collect()
                        })
                        .collect();
                    (first.scenes.clone(), first.stages.clone(), matrix)
                }
                None => (Vec::new(), Vec::new(), Vec::new()),
            };
            let (over_walks, per_walk) = if walks.len() > 1 {
                let per_walk_means = |name: &str| -> Vec<(String, Option<f64>)> {
                    let Some(m) = metric(name) else { return Vec::new() };
                    walk_names
                        .iter()
                        .enumerate()
                        .map(|(w, walk)| {
                            let values: Vec<f64> = group
                                .iter()
                                .filter(|r| r.plan.walk == w)
                                .filter_map(|r| (m.value)(&r.report))
                                .collect();
                            (walk.clone(), MeanStd::of(&values).map(|v| v.mean))
                        })
                        .collect()
                };
                let over = OVER_WALKS
                    .iter()
                    .map(|name| {
                        let means: Vec<f64> = per_walk_means(name).into_iter().filter_map(|(_, v)| v).collect();
                        ((*name).to_owned(), Interval::of(&means))
                    })
                    .collect();
                (over, per_walk_means("average_final_iou"))
            } else {
                (Vec::new(), Vec::new())
            };
            let mut seeds: Vec<u64> = group.iter().map(|r| r.plan.seed).collect();
            seeds.dedup();
            rows.push(SummaryRow {
                variant: run.plan.variant.clone(),
                point: run.plan.point.clone(),
                sweep: run.plan.sweep.clone(),
                seeds,
                metrics,
                scenes,
                stages,
                iou_matrix,
                over_walks,
                per_walk,
            });
        }
        let reference = config
            .reference
            .clone()
            .or_else(|| runs.iter().find(|r| r.plan.point == "base").map(|r| r.plan.variant.clone()));
        let paired = reference.as_deref().map_or_else(Vec::new, |reference| paired_comparisons(runs, reference));
        let annotation_by_scene = annotation_by_scene(runs);
        let final_iou_by_scene = final_by_scene(runs, |m| m.iou);
        let final_miou_by_scene = final_by_scene(runs, |m| m.miou);
        let floors = walk_names
            .iter()
            .enumerate()
            .filter_map(|(w, _)| runs.iter().find(|r| r.plan.walk == w).map(|r| WalkFloors::of(&r.report)))
            .collect();
        let first = &walks[0];
        Self {
            ablation: config.name.clone(),
            walk: walk_names.join(", "),
            walks: walk_names.clone(),
            train_frames: walks.iter().map(|w| w.train_frames().count()).sum(),
            test_frames: walks.iter().map(|w| w.test_frames().count()).sum(),
            width: first.meta.camera.width,
            height: first.meta.camera.height,
            seeds: config.seeds.clone(),
            jobs: options.jobs,
            textures: match options.texture_set(&config.walk) {
                imost_sim::TextureSet::Fetched => "fetched",
                imost_sim::TextureSet::Builtin => "builtin",
            }
            .to_owned(),
            rows,
            annotation_by_scene,
            final_iou_by_scene,
            final_miou_by_scene,
            reference,
            paired,
            floors,
        }
    }

    /// Writes `report.md`, `summary.csv`, `runs.csv` and `results.json` into `out`.
    pub fn write(&self, out: &Path, runs: &[FinishedRun]) -> Result<()> {
        write_atomically(&out.join("report.md"), self.markdown().as_bytes())?;
        write_atomically(&out.join("summary.csv"), self.summary_csv()?.as_bytes())?;
        write_atomically(&out.join("runs.csv"), runs_csv(runs)?.as_bytes())?;
        let reports: Vec<serde_json::Value> = runs
            .iter()
            .map(|r| {
                serde_json::json!({
                    "variant": r.plan.variant,
                    "point": r.plan.point,
                    "seed": r.plan.seed,
                    "walk": r.plan.walk_name,
                    "dir": r.plan.dir,
                    "report": r.report,
                })
            })
            .collect();
        let json = serde_json::json!({ "summary": self, "runs": reports });
        let text = serde_json::to_string_pretty(&json)
            .map_err(|e| Error::InvalidInput(format!("cannot encode the results: {e}")))?;
        write_atomically(&out.join("results.json"), text.as_bytes())
    }

    fn base_rows(&self) -> impl Iterator<Item = &SummaryRow> {
        self.rows.iter().filter(|r| r.point == "base")
    }

    /// The whole report as Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "# Ablation `{}`\n", self.ablation);
        let _ = writeln!(
            out,
            "Walk `{}` at {}×{}: {} train and {} test frames. Every number is mean ± sample std \
             over the runs (seeds {:?}, and walks where there are several). Final metrics are over \
             all test frames; the continual columns come from the accuracy matrix (IoU on every \
             scene's test frames after each stage, a contiguous run of one scene's train frames). \
             Frames per second are of the whole online loop, with {} run(s) at once.\n",
            self.walk, self.width, self.height, self.train_frames, self.test_frames, self.seeds, self.jobs
        );
        let _ = writeln!(
            out,
            "`mIoU` is the mean of both classes' IoU (traversable and not) at 0.5; `IoU` and the \
             average final IoU are the paper's, of the traversable class only. {SELECTION_RULE}\n"
        );
        if self.textures == "fetched" {
            let _ = writeln!(
                out,
                "The family's walks are made of the fetched texture set (`cargo xtask fetch-textures`: \
                 Debian's extremetuxracer-data photographs for the roles `imost_sim::family::FETCHED` \
                 lists, the built-in textures elsewhere); layouts, colours and cameras are those of \
                 the built-in set's walks of the same seeds.\n"
            );
        }
        if self.walks.len() > 1 {
            let _ = writeln!(
                out,
                "{} walks ({}): the tables below pool every run (walks × seeds); the interval columns \
                 are over walks, of each walk's mean over seeds.\n",
                self.walks.len(),
                self.walks.join(", ")
            );
        }
        let _ = writeln!(out, "## Variants\n");
        self.table(&mut out, self.base_rows().collect(), |r| r.variant.clone());
        self.floors_markdown(&mut out);
        if self.walks.len() > 1 {
            self.over_walks_markdown(&mut out);
        }
        let swept: Vec<&String> = {
            let mut keys: Vec<&String> = self.rows.iter().filter_map(|r| r.sweep.as_ref().map(|(k, _)| k)).collect();
            keys.dedup();
            keys
        };
        for key in swept {
            let _ = writeln!(out, "\n## Sweep of `{key}`\n");
            let rows: Vec<&SummaryRow> =
                self.rows.iter().filter(|r| r.sweep.as_ref().is_some_and(|(k, _)| k == key)).collect();
            self.table(&mut out, rows, |r| format!("{} {}", r.variant, r.point));
            let _ = writeln!(out, "\n![IoU and clusters against {key}](plots/sweep-{}.png)", super::file_part(key));
        }
        let on = if self.walks.len() > 1 { format!(" on walk `{}`", self.walks[0]) } else { String::new() };
        let _ = writeln!(out, "\n## Accuracy matrices (IoU, mean over seeds{on})\n");
        for row in self.base_rows() {
            if row.iou_matrix.is_empty() {
                continue;
            }
            let _ = writeln!(
                out,
                "**{}**: rows are after each stage (a run of one scene's train frames), columns the scene scored.\n",
                row.variant
            );
            let _ = writeln!(out, "| after \\ on | {} |", row.scenes.join(" | "));
            let _ = writeln!(out, "|---|{}", "---|".repeat(row.scenes.len()));
            for (stage, cells) in row.stages.iter().zip(&row.iou_matrix) {
                let cells: Vec<String> =
                    cells.iter().map(|v| v.map_or("–".to_owned(), |v| format!("{v:.3}"))).collect();
                let _ = writeln!(out, "| {stage} | {} |", cells.join(" | "));
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(
            out,
            "Plots: `plots/matrix-<variant>.png` (the matrices), `plots/iou-over-time.png` (each scene's IoU after each stage, per variant), `plots/reliability.png` (share traversable against the predicted score, per variant; ECE in the table). Overlays: `overlays.png` (image, ground truth, prediction on test frames of each scene, one row per variant, seed {}), `probes.png` (the same on probe frames, of things no train frame showed) and `look-at.png` (the pictures looked at, when the file names some). The never-seen columns are the share of probe pixels whose material no train frame showed, and that are not traversable, called traversable (score ≥ 0.5; lower is better).\n",
            self.seeds.first().copied().unwrap_or_default()
        );
        scene_table(
            &mut out,
            "## Annotation IoU per scene (the annotator's train masks against ground truth, pooled over runs)",
            &self.annotation_by_scene,
            None,
        );
        scene_table(
            &mut out,
            "## Final IoU per scene type (traversable class, mean over the runs that have the scene)",
            &self.final_iou_by_scene,
            None,
        );
        scene_table(
            &mut out,
            "## Final mIoU per scene type (both classes, mean over the runs that have the scene)",
            &self.final_miou_by_scene,
            None,
        );
        if let Some((_, oracle)) = self.final_miou_by_scene.iter().find(|(v, _)| v == ORACLE_LABELS) {
            scene_table(
                &mut out,
                &format!(
                    "## Gap to `{ORACLE_LABELS}` per scene type (final mIoU, variant − ceiling; the \
                     annotation's cost where the variant shares the ceiling's learner and memory)"
                ),
                &self.final_miou_by_scene,
                Some(oracle),
            );
        }
        self.ceilings_markdown(&mut out);
        let _ = writeln!(out, "## Orderings\n");
        for line in self.orderings() {
            let _ = writeln!(out, "- {line}");
        }
        out
    }

    /// Each variant's share of the `oracle-labels` ceiling, when the ablation runs it.
    fn ceilings_markdown(&self, out: &mut String) {
        let Some(oracle) = self.base_rows().find(|r| r.variant == ORACLE_LABELS) else { return };
        let _ = writeln!(
            out,
            "## Share of the ceiling\n\nEach variant's mean over runs divided by `{ORACLE_LABELS}`'s \
             (the same features, learner and memory as `imost-embedded`, trained on exact masks). \
             `oracle-joint` keeps every node and trains on the whole walk at once after the stream.\n"
        );
        let _ = writeln!(
            out,
            "| variant | mIoU | share of ceiling (mIoU) | avg final IoU | share of ceiling (avg final IoU) |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|");
        let mean = |r: &SummaryRow, name: &str| r.metric(name).map(|m| m.mean);
        for row in self.base_rows() {
            let cell = |name: &str| {
                let (v, c) = (mean(row, name), mean(oracle, name));
                let value = v.map_or("–".to_owned(), |v| format!("{v:.3}"));
                let share =
                    v.zip(c).filter(|(_, c)| *c > 0.0).map_or("–".to_owned(), |(v, c)| format!("{:.3}", v / c));
                format!("{value} | {share}")
            };
            let _ = writeln!(out, "| {} | {} | {} |", row.variant, cell("miou"), cell("average_final_iou"));
        }
        let _ = writeln!(out);
    }

    /// The two constant maps on every walk.
    fn floors_markdown(&self, out: &mut String) {
        if self.floors.is_empty() {
            return;
        }
        let _ = writeln!(
            out,
            "\n## Floors\n\nWhat a map scores on each walk's test frames when it calls every pixel \
             traversable, or none: a variant that does not clear both on `mIoU` has given up on a class.\n"
        );
        let _ = writeln!(
            out,
            "| walk | everything: IoU | everything: avg final IoU | everything: mIoU | nothing: IoU | nothing: mIoU |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|");
        let f = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{v:.4}"));
        for floors in &self.floors {
            let (all, none) = (&floors.everything_traversable, &floors.nothing_traversable);
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} |",
                floors.walk,
                f(all.iou),
                f(all.average_final_iou),
                f(all.miou),
                f(none.iou),
                f(none.miou)
            );
        }
    }

    /// The intervals over walks, each variant's walks, the paired comparisons and the
    /// targets.
    fn over_walks_markdown(&self, out: &mut String) {
        let interval = |i: Option<Interval>| {
            i.map_or("–".to_owned(), |i| format!("{:.3} [{:.3}, {:.3}]", i.mean, i.low, i.high))
        };
        let _ = writeln!(out, "\n## Over walks (mean [95 % interval], n = {} walks)\n", self.walks.len());
        let headers: Vec<&str> = OVER_WALKS.iter().filter_map(|n| metric(n).map(|m| m.header)).collect();
        let _ = writeln!(out, "| variant | {} | worst walk (avg final IoU) |", headers.join(" | "));
        let _ = writeln!(out, "|---|{}---|", "---|".repeat(headers.len()));
        for row in self.base_rows() {
            let cells: Vec<String> = OVER_WALKS.iter().map(|n| interval(row.over_walks(n))).collect();
            let worst = row.worst_walk().map_or("–".to_owned(), |(w, v)| format!("{w}: {v:.3}"));
            let _ = writeln!(out, "| {} | {} | {worst} |", row.variant, cells.join(" | "));
        }
        let _ = writeln!(out, "\n### Average final IoU per walk (mean over seeds)\n");
        let _ = writeln!(out, "| variant | {} |", self.walks.join(" | "));
        let _ = writeln!(out, "|---|{}", "---|".repeat(self.walks.len()));
        for row in self.base_rows() {
            let cells: Vec<String> =
                row.per_walk.iter().map(|(_, v)| v.map_or("–".to_owned(), |v| format!("{v:.3}"))).collect();
            let _ = writeln!(out, "| {} | {} |", row.variant, cells.join(" | "));
        }
        if let Some(reference) = &self.reference {
            let _ = writeln!(
                out,
                "\n## Paired comparisons with `{reference}`\n\nEach run of a variant is paired with \
                 `{reference}`'s on the same walk and seed (a sweep point's with its own variant's \
                 base, named in the second column). The difference is variant − reference; \
                 the interval is a bootstrap that resamples walks, then seeds within them (10 000 \
                 resamples, seeded); p is Wilcoxon's signed-rank test, two-sided. A difference is \
                 called real when the interval excludes 0 and p < 0.05.\n"
            );
            let _ = writeln!(
                out,
                "| variant | against | metric | pairs | difference | 95 % bootstrap | Wilcoxon p | verdict |"
            );
            let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
            for c in &self.paired {
                let verdict = match (c.is_real(), c.mean_difference > 0.0) {
                    (false, _) => "noise",
                    (true, true) => "real: higher",
                    (true, false) => "real: lower",
                };
                let p = c.wilcoxon_p.map_or("–".to_owned(), |p| format!("{p:.4}"));
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} | {:+.4} | [{:+.4}, {:+.4}] | {p} | {verdict} |",
                    c.variant, c.reference, c.metric, c.pairs, c.mean_difference, c.bootstrap_low, c.bootstrap_high
                );
            }
        }
        let _ = writeln!(out, "\n## Targets\n");
        for line in self.targets() {
            let _ = writeln!(out, "- {line}");
        }
        let _ = writeln!(out);
    }

    /// Issues 17's and 29's targets for the reference variant on a walk family, met or not.
    pub fn targets(&self) -> Vec<String> {
        let Some(reference) = self.reference.as_deref() else { return Vec::new() };
        let Some(row) = self.base_rows().find(|r| r.variant == reference) else { return Vec::new() };
        let verdict = |met: bool| if met { "met" } else { "not met" };
        let mut lines = Vec::new();
        if let Some(avg) = row.over_walks("average_final_iou") {
            lines.push(format!(
                "{reference}: average final IoU {:.3} over walks (target ≥ 0.92): {}.",
                avg.mean,
                verdict(avg.mean >= 0.92)
            ));
        }
        if let Some((walk, worst)) = row.worst_walk() {
            lines.push(format!(
                "{reference}: worst walk {walk} at {worst:.3} (target: none under 0.85): {}.",
                verdict(worst >= 0.85)
            ));
        }
        if let Some(f) = row.over_walks("forgetting_iou") {
            lines.push(format!("{reference}: forgetting {:.3} (target ≤ 0.03): {}.", f.mean, verdict(f.mean <= 0.03)));
        }
        if let Some(a) = row.over_walks("annotation_iou") {
            lines.push(format!(
                "{reference}: annotation IoU {:.3} (target ≥ 0.90): {}.",
                a.mean,
                verdict(a.mean >= 0.90)
            ));
        }
        if let Some(auroc) = row.over_walks("auroc") {
            lines.push(format!(
                "{reference}: AUROC {:.3} over walks (target ≥ 0.95): {}.",
                auroc.mean,
                verdict(auroc.mean >= 0.95)
            ));
        }
        let oracle = self.base_rows().find(|r| r.variant == ORACLE_LABELS).and_then(|r| r.metric("miou"));
        if let (Some(miou), Some(oracle)) = (row.metric("miou"), oracle) {
            let share = miou.mean / oracle.mean;
            lines.push(format!(
                "{reference}: mIoU {:.3}, {share:.3} of {ORACLE_LABELS}' {:.3} (target ≥ 0.95): {}.",
                miou.mean,
                oracle.mean,
                verdict(share >= 0.95)
            ));
        }
        for rival in ["wvn", "imost-wo-idm"] {
            let ahead = |metric: &str| {
                self.paired
                    .iter()
                    .find(|c| c.variant == rival && c.reference == reference && c.metric == metric)
                    .map(|c| c.is_real() && c.mean_difference < 0.0)
            };
            if let (Some(miou), Some(average)) = (ahead("miou"), ahead("average_final_iou")) {
                lines.push(format!(
                    "{reference} ahead of {rival} by a real margin on mIoU ({}) and on average final IoU ({}): {}.",
                    if miou { "yes" } else { "no" },
                    if average { "yes" } else { "no" },
                    verdict(miou && average)
                ));
            }
        }
        // The ceilings are not rivals.
        let versus: Vec<&PairedComparison> = self
            .paired
            .iter()
            .filter(|c| {
                c.metric == "average_final_iou" && c.reference == reference && !c.variant.starts_with("oracle-")
            })
            .collect();
        if !versus.is_empty() {
            let beaten: Vec<&str> =
                versus.iter().filter(|c| c.is_real() && c.mean_difference < 0.0).map(|c| c.variant.as_str()).collect();
            let not: Vec<&str> = versus
                .iter()
                .filter(|c| !(c.is_real() && c.mean_difference < 0.0))
                .map(|c| c.variant.as_str())
                .collect();
            lines.push(format!(
                "{reference} better than every other variant on average final IoU by a real margin: {}{}.",
                verdict(not.is_empty()),
                if not.is_empty() {
                    String::new()
                } else {
                    format!(
                        " (real: {}; not: {})",
                        if beaten.is_empty() { "none".into() } else { beaten.join(", ") },
                        not.join(", ")
                    )
                }
            ));
        }
        lines
    }

    fn table(&self, out: &mut String, rows: Vec<&SummaryRow>, label: impl Fn(&SummaryRow) -> String) {
        let headers: Vec<&str> = METRICS.iter().map(|m| m.header).collect();
        let _ = writeln!(out, "| variant | {} |", headers.join(" | "));
        let _ = writeln!(out, "|---|{}", "---|".repeat(headers.len()));
        for row in rows {
            let cells: Vec<String> = METRICS
                .iter()
                .map(|m| match row.metric(m.name) {
                    Some(v) if v.n > 1 => format!("{:.*} ± {:.*}", m.decimals, v.mean, m.decimals, v.std),
                    Some(v) => format!("{:.*}", m.decimals, v.mean),
                    None => "–".to_owned(),
                })
                .collect();
            let _ = writeln!(out, "| {} | {} |", label(row), cells.join(" | "));
        }
    }

    /// Whether the paper's ordering on IoU and the forgetting claims hold, as sentences.
    pub fn orderings(&self) -> Vec<String> {
        let base: Vec<&SummaryRow> = self.base_rows().collect();
        let find = |name: &str| base.iter().find(|r| r.variant == name).copied();
        let mut lines = Vec::new();
        let iou = |r: &SummaryRow| r.metric("iou").map(|m| m.mean);
        let chain: Vec<&SummaryRow> =
            ["imost-embedded", "imost-wo-idm", "imost-wo-sam", "wvn"].iter().filter_map(|n| find(n)).collect();
        if chain.len() >= 2 {
            let names: Vec<String> = chain
                .iter()
                .map(|r| format!("{} ({})", r.variant, iou(r).map_or("–".into(), |v| format!("{v:.3}"))))
                .collect();
            let broken: Vec<String> = chain
                .windows(2)
                .filter(|w| !matches!((iou(w[0]), iou(w[1])), (Some(a), Some(b)) if a > b))
                .map(|w| format!("{} ≤ {}", w[0].variant, w[1].variant))
                .collect();
            if broken.is_empty() {
                lines.push(format!("The paper's IoU ordering holds: {}.", names.join(" > ")));
            } else {
                lines.push(format!(
                    "The paper's IoU ordering ({}) does not hold where {}.",
                    names.join(" > "),
                    broken.join(", ")
                ));
            }
        }
        let forgetting = |r: &SummaryRow| r.metric("forgetting_iou").map(|m| m.mean);
        if let Some(imost) = find("imost-embedded") {
            for other in ["imost-wo-idm", "wvn"].iter().filter_map(|n| find(n)) {
                if let (Some(a), Some(b)) = (forgetting(imost), forgetting(other)) {
                    let verdict = if a < b { "forgets less than" } else { "does not forget less than" };
                    lines.push(format!("{} ({a:.3}) {verdict} {} ({b:.3}).", imost.variant, other.variant));
                }
            }
            let avg = imost.metric("average_final_iou").map(|m| m.mean);
            if let (Some(avg), Some(f)) = (avg, forgetting(imost)) {
                let meets = avg >= 0.90 && f <= 0.03;
                lines.push(format!(
                    "{}: average final IoU {avg:.3} (target ≥ 0.90), forgetting {f:.3} (target ≤ 0.03): {}.",
                    imost.variant,
                    if meets { "met" } else { "not met" }
                ));
            }
            if let Some(fps) = imost.metric("frames_per_second").map(|m| m.mean) {
                let verdict = match (fps >= 10.0, self.jobs) {
                    (true, _) => "met",
                    (false, 1) => "not met",
                    (false, _) => "not met with runs sharing the cores (measure with --jobs 1)",
                };
                lines.push(format!("{}: {fps:.1} frames/s (target ≥ 10): {verdict}.", imost.variant));
            }
            let average = |r: &SummaryRow| r.metric("average_final_iou").map(|m| m.mean);
            if let Some(raw) = find("imost-wo-refiner")
                && let (Some(a), Some(b)) = (average(imost), average(raw))
            {
                lines.push(format!(
                    "The refiner moves {}'s average final IoU by {:+.3} ({b:.3} without it, {a:.3} with it).",
                    imost.variant,
                    a - b
                ));
            }
        }
        lines
    }

    fn summary_csv(&self) -> Result<String> {
        let mut writer = csv::Writer::from_writer(Vec::new());
        let mut header = vec!["variant".to_owned(), "point".to_owned(), "seeds".to_owned()];
        for m in &METRICS {
            header.push(format!("{}_mean", m.name));
            header.push(format!("{}_std", m.name));
        }
        writer.write_record(&header).map_err(csv_error)?;
        for row in &self.rows {
            let mut record = vec![row.variant.clone(), row.point.clone(), row.seeds.len().to_string()];
            for m in &METRICS {
                match row.metric(m.name) {
                    Some(v) => record.extend([v.mean.to_string(), v.std.to_string()]),
                    None => record.extend([String::new(), String::new()]),
                }
            }
            writer.write_record(&record).map_err(csv_error)?;
        }
        finish_csv(writer)
    }
}

/// Per base variant, `value` of each scene's final metrics, mean over the runs that
/// have the scene (scenes in first-seen order).
fn final_by_scene(runs: &[FinishedRun], value: fn(&BinaryMetrics) -> Option<f64>) -> Vec<(String, SceneValues)> {
    // (variant, (scene, values)), in first-seen order.
    type PerScene = Vec<(String, Vec<f64>)>;
    let mut out: Vec<(String, PerScene)> = Vec::new();
    for run in runs.iter().filter(|r| r.plan.point == "base") {
        let at = match out.iter().position(|(v, _)| *v == run.plan.variant) {
            Some(at) => at,
            None => {
                out.push((run.plan.variant.clone(), Vec::new()));
                out.len() - 1
            }
        };
        for scene in &run.report.per_scene {
            let values = &mut out[at].1;
            let slot = match values.iter().position(|(s, _)| *s == scene.scene) {
                Some(slot) => slot,
                None => {
                    values.push((scene.scene.clone(), Vec::new()));
                    values.len() - 1
                }
            };
            values[slot].1.extend(value(&scene.metrics));
        }
    }
    out.into_iter()
        .map(|(v, scenes)| {
            (v, scenes.into_iter().map(|(s, values)| (s, MeanStd::of(&values).map(|m| m.mean))).collect())
        })
        .collect()
}

/// A table of one value per variant and scene; with `minus`, each cell less that row's
/// value of the same scene (a gap to a ceiling).
fn scene_table(out: &mut String, title: &str, rows: &[(String, SceneValues)], minus: Option<&SceneValues>) {
    let mut scenes: Vec<&str> = Vec::new();
    for (_, by_scene) in rows {
        for (scene, _) in by_scene {
            if !scenes.contains(&scene.as_str()) {
                scenes.push(scene);
            }
        }
    }
    if scenes.is_empty() {
        return;
    }
    let _ = writeln!(out, "{title}\n");
    let _ = writeln!(out, "| variant | {} |", scenes.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(scenes.len()));
    let find = |by_scene: &SceneValues, s: &str| by_scene.iter().find(|(n, _)| n == s).and_then(|(_, v)| *v);
    for (variant, by_scene) in rows {
        let cells: Vec<String> = scenes
            .iter()
            .map(|s| match minus {
                None => find(by_scene, s).map_or("–".to_owned(), |v| format!("{v:.3}")),
                Some(ceiling) => {
                    find(by_scene, s).zip(find(ceiling, s)).map_or("–".to_owned(), |(v, c)| format!("{:+.3}", v - c))
                }
            })
            .collect();
        let _ = writeln!(out, "| {variant} | {} |", cells.join(" | "));
    }
    let _ = writeln!(out);
}

/// Per base variant and per sweep point of an annotator key (the only points that change
/// the masks), the annotation IoU of each scene over all its runs.
fn annotation_by_scene(runs: &[FinishedRun]) -> Vec<(String, SceneValues)> {
    let mut out: Vec<(String, Vec<imost_pipeline::report::AnnotationCounts>)> = Vec::new();
    for run in runs.iter().filter(|r| r.plan.point == "base" || r.plan.point.starts_with("annotator.")) {
        let label = if run.plan.point == "base" {
            run.plan.variant.clone()
        } else {
            format!("{} {}", run.plan.variant, run.plan.point)
        };
        let at = match out.iter().position(|(v, _)| *v == label) {
            Some(at) => at,
            None => {
                out.push((label, Vec::new()));
                out.len() - 1
            }
        };
        for counts in &run.report.annotation_per_scene {
            let pooled = &mut out[at].1;
            match pooled.iter_mut().find(|c| c.scene == counts.scene) {
                Some(c) => c.counts.merge(&counts.counts),
                None => pooled.push(counts.clone()),
            }
        }
    }
    out.into_iter().map(|(v, counts)| (v, counts.iter().map(|c| (c.scene.clone(), c.iou())).collect())).collect()
}

/// Every other base variant against `reference`, then every sweep point against its own
/// variant's base, on each [`OVER_WALKS`] metric, paired by walk and seed.
fn paired_comparisons(runs: &[FinishedRun], reference: &str) -> Vec<PairedComparison> {
    let label_of = |r: &FinishedRun| {
        if r.plan.point == "base" { r.plan.variant.clone() } else { format!("{} {}", r.plan.variant, r.plan.point) }
    };
    // (label, the label it is compared with), in run order.
    let mut groups: Vec<(String, String)> = Vec::new();
    for run in runs {
        let against = match run.plan.point.as_str() {
            "base" if run.plan.variant == reference => continue,
            "base" => reference.to_owned(),
            _ => run.plan.variant.clone(),
        };
        let label = label_of(run);
        if !groups.iter().any(|(l, _)| *l == label) {
            groups.push((label, against));
        }
    }
    let mut comparisons = Vec::new();
    for (label, against) in &groups {
        for name in OVER_WALKS {
            let Some(m) = metric(name) else { continue };
            let pairs: Vec<Pair> = runs
                .iter()
                .filter(|r| label_of(r) == *label)
                .filter_map(|r| {
                    let twin = runs.iter().find(|t| {
                        t.plan.point == "base"
                            && t.plan.variant == *against
                            && t.plan.walk == r.plan.walk
                            && t.plan.seed == r.plan.seed
                    })?;
                    let difference = (m.value)(&r.report)? - (m.value)(&twin.report)?;
                    Some(Pair { walk: r.plan.walk_name.clone(), difference })
                })
                .collect();
            comparisons.extend(PairedComparison::new(label, against, name, &pairs));
        }
    }
    comparisons
}

fn runs_csv(runs: &[FinishedRun]) -> Result<String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["variant", "point", "seed", "walk"];
    header.extend(METRICS.iter().map(|m| m.name));
    writer.write_record(&header).map_err(csv_error)?;
    for run in runs {
        let mut record = vec![
            run.plan.variant.clone(),
            run.plan.point.clone(),
            run.plan.seed.to_string(),
            run.plan.walk_name.clone(),
        ];
        record.extend(METRICS.iter().map(|m| (m.value)(&run.report).map_or(String::new(), |v| v.to_string())));
        writer.write_record(&record).map_err(csv_error)?;
    }
    finish_csv(writer)
}

fn csv_error(e: csv::Error) -> Error {
    Error::InvalidInput(format!("cannot write CSV: {e}"))
}

fn finish_csv(writer: csv::Writer<Vec<u8>>) -> Result<String> {
    let bytes = writer.into_inner().map_err(|e| Error::InvalidInput(format!("cannot write CSV: {e}")))?;
    String::from_utf8(bytes).map_err(|e| Error::InvalidInput(format!("CSV is not UTF-8: {e}")))
}

//! The ablation's numbers: mean ± std over runs (seeds, and walks) per variant and sweep
//! point, written as `report.md` (the paper's Table III layout plus the continual
//! columns), CSV and JSON; on several walks also each variant's 95 % interval over walks,
//! its worst walk, and its paired comparison with the reference variant.

use std::fmt::Write as _;
use std::path::Path;

use imost_core::walk::Walk;
use imost_core::{Error, Result};

use super::stats::{Interval, Pair, PairedComparison};
use super::{AblationConfig, AblationOptions, FinishedRun};
use crate::report::{RunReport, write_atomically};

/// A number every run reports, by column name.
pub struct Metric {
    pub name: &'static str,
    pub header: &'static str,
    /// Printed with this many decimals.
    pub decimals: usize,
    pub value: fn(&RunReport) -> Option<f64>,
}

/// The report's columns, in order.
pub const METRICS: [Metric; 15] = [
    Metric { name: "auroc", header: "AUROC↑", decimals: 4, value: |r| r.overall.auroc },
    Metric { name: "beta", header: "β↓", decimals: 4, value: |r| r.overall.beta },
    Metric { name: "f1", header: "F1↑", decimals: 4, value: |r| r.overall.f1 },
    Metric { name: "precision", header: "Precision↑", decimals: 4, value: |r| r.overall.precision },
    Metric { name: "recall", header: "Recall↑", decimals: 4, value: |r| r.overall.recall },
    Metric { name: "iou", header: "IoU↑", decimals: 4, value: |r| r.overall.iou },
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

/// The metrics reported over walks and compared pair by pair.
pub const OVER_WALKS: [&str; 4] = ["average_final_iou", "forgetting_iou", "iou", "annotation_iou"];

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
    pub rows: Vec<SummaryRow>,
    /// Per base variant, the annotation's IoU per scene, pooled over its runs (pixel
    /// counts summed, so a scene that two walks share counts once per pixel).
    #[serde(default)]
    pub annotation_by_scene: Vec<(String, SceneValues)>,
    /// The variant the others are compared with.
    #[serde(default)]
    pub reference: Option<String>,
    /// Every other base variant against the reference, on each [`OVER_WALKS`] metric,
    /// over the runs they share (same walk and seed).
    #[serde(default)]
    pub paired: Vec<PairedComparison>,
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
            rows,
            annotation_by_scene,
            reference,
            paired,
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
            "Plots: `plots/matrix-<variant>.png` (the matrices), `plots/iou-over-time.png` (each scene's IoU after each stage, per variant). Overlays: `overlays.png` (image, ground truth, prediction on test frames of each scene, one row per variant, seed {}).\n",
            self.seeds.first().copied().unwrap_or_default()
        );
        let mut scenes: Vec<&str> = Vec::new();
        for (_, by_scene) in &self.annotation_by_scene {
            for (scene, _) in by_scene {
                if !scenes.contains(&scene.as_str()) {
                    scenes.push(scene);
                }
            }
        }
        if !scenes.is_empty() {
            let _ = writeln!(
                out,
                "## Annotation IoU per scene (the annotator's train masks against ground truth, pooled over runs)\n"
            );
            let _ = writeln!(out, "| variant | {} |", scenes.join(" | "));
            let _ = writeln!(out, "|---|{}", "---|".repeat(scenes.len()));
            for (variant, by_scene) in &self.annotation_by_scene {
                let cells: Vec<String> = scenes
                    .iter()
                    .map(|s| {
                        by_scene
                            .iter()
                            .find(|(n, _)| n == s)
                            .and_then(|(_, v)| *v)
                            .map_or("–".to_owned(), |v| format!("{v:.3}"))
                    })
                    .collect();
                let _ = writeln!(out, "| {variant} | {} |", cells.join(" | "));
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(out, "## Orderings\n");
        for line in self.orderings() {
            let _ = writeln!(out, "- {line}");
        }
        out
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

    /// Issue 17's targets for the reference variant on a walk family, met or not.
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
        let versus: Vec<&PairedComparison> =
            self.paired.iter().filter(|c| c.metric == "average_final_iou" && c.reference == reference).collect();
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

/// Per base variant, the annotation IoU of each scene over all its runs.
fn annotation_by_scene(runs: &[FinishedRun]) -> Vec<(String, SceneValues)> {
    let mut out: Vec<(String, Vec<crate::report::AnnotationCounts>)> = Vec::new();
    for run in runs.iter().filter(|r| r.plan.point == "base") {
        let at = match out.iter().position(|(v, _)| *v == run.plan.variant) {
            Some(at) => at,
            None => {
                out.push((run.plan.variant.clone(), Vec::new()));
                out.len() - 1
            }
        };
        for counts in &run.report.annotation_per_scene {
            let pooled = &mut out[at].1;
            match pooled.iter_mut().find(|c| c.scene == counts.scene) {
                Some(c) => {
                    c.true_positive += counts.true_positive;
                    c.false_positive += counts.false_positive;
                    c.false_negative += counts.false_negative;
                    c.true_negative += counts.true_negative;
                }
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

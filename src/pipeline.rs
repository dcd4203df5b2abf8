//! The online loop (paper Fig. 2) and the evaluation after it.
//!
//! For each train frame in stream order: features → footprint prompts (eq. 1) →
//! annotation → image node N(F, M, V) → memory insert → K learner steps on batches the
//! memory samples, with per-node losses fed back. Then every test frame is predicted
//! and scored against its ground truth, overall and per scene.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use imost_core::config::{Components, PipelineConfig};
use imost_core::footprint::{FootprintParams, project_footprints};
use imost_core::init::rng_for;
use imost_core::metrics::MetricsAccumulator;
use imost_core::node::{NodeStats, PixelSamples};
use imost_core::walk::Walk;
use imost_core::{Error, ImageNode, Label, Pose, Result};
use indicatif::{ProgressBar, ProgressStyle};

use crate::overlay::write_overlay;
use crate::report::{MemoryReport, RunReport, SceneMetrics, StreamReport, write_atomically};

/// How a run reports progress and where it writes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Folder for `metrics.json`, `events.jsonl`, `learner.safetensors` and `overlays/`.
    pub out: PathBuf,
    /// No progress bars.
    pub quiet: bool,
}

/// Runs `config` on `walk`: streams, learns, evaluates, and writes the results to
/// `options.out`. Returns what `metrics.json` holds.
pub fn run(config: &PipelineConfig, walk: &Walk, options: &RunOptions) -> Result<RunReport> {
    let mut components = config.build()?;
    fs::create_dir_all(&options.out).map_err(|e| Error::io(&options.out, e))?;
    let stream = stream(config, walk, &mut components, options)?;
    let (overall, per_scene) = evaluate(config, walk, &components, options)?;
    let weights = options.out.join("learner.safetensors");
    components.learner.save(&weights)?;
    let report = RunReport {
        config: config.name.clone(),
        walk: walk.meta.name.clone(),
        seed: config.seed,
        overall,
        per_scene,
        annotation: stream.annotation,
        memory: MemoryReport {
            nodes: components.memory.len(),
            bytes: components.memory.memory_bytes(),
            clusters: components.memory.clusters(),
        },
        stream: stream.report,
    };
    report.write_json(&options.out.join("metrics.json"))?;
    Ok(report)
}

struct StreamOutcome {
    report: StreamReport,
    annotation: Option<imost_core::metrics::BinaryMetrics>,
}

fn progress_bar(len: usize, message: &'static str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len as u64);
    if let Ok(style) = ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {per_sec} eta {eta}") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(message);
    bar
}

fn stream(
    config: &PipelineConfig,
    walk: &Walk,
    components: &mut Components,
    options: &RunOptions,
) -> Result<StreamOutcome> {
    let meta = &walk.meta;
    let train: Vec<_> = walk.train_frames().collect();
    let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
    let params = FootprintParams { d_max_m: config.online.d_max_m, footprint_width_m: meta.footprint_width_m };
    let mut node_rng = rng_for(config.seed, "node.pixels");
    let mut sample_rng = rng_for(config.seed, "memory.sample");
    let mut step_rng = rng_for(config.seed, "learner.step");
    let events_path = options.out.join("events.jsonl");
    let mut events = std::io::BufWriter::new(fs::File::create(&events_path).map_err(|e| Error::io(&events_path, e))?);
    let mut annotation = MetricsAccumulator::new();
    let mut has_annotation_truth = false;
    let (mut without_supervision, mut offered, mut steps) = (0, 0, 0);
    let mut final_loss = None;
    let mut travel_m = 0.0;
    let bar = progress_bar(train.len(), "stream", options.quiet);
    let started = Instant::now();
    for (i, frame) in train.iter().enumerate() {
        if i > 0 {
            travel_m += (poses[i].translation.vector - poses[i - 1].translation.vector).norm();
        }
        let image = walk.load_image(frame)?;
        let features = components.extractor.extract(&image)?;
        let prompts =
            project_footprints(&meta.camera, &meta.base_from_camera, &meta.base_from_footprint, &poses, i, &params);
        let mask = components.annotator.annotate(&image, &features, &prompts)?;
        if let Some(truth) = walk.load_mask(frame)? {
            let scores: Vec<f32> =
                mask.labels().iter().map(|l| f32::from(u8::from(*l == Label::Traversable))).collect();
            annotation.push(&scores, truth.labels())?;
            has_annotation_truth = true;
        }
        bar.inc(1);
        if mask.count(Label::Traversable) < config.online.min_traversable_pixels {
            without_supervision += 1;
            continue;
        }
        let node = ImageNode {
            id: frame.index,
            scene: frame.scene.clone(),
            world_from_base: frame.world_from_base,
            travel_m,
            stats: NodeStats::of_traversable(&features, &mask)?,
            samples: PixelSamples::draw(&features, &mask, config.online.pixels_per_node, &mut node_rng)?,
        };
        offered += 1;
        for event in components.memory.insert(node) {
            let line = serde_json::json!({ "frame": frame.index, "event": event });
            writeln!(events, "{line}").map_err(|e| Error::io(&events_path, e))?;
        }
        for _ in 0..config.online.steps_per_frame {
            let report = {
                let batch = components.memory.sample(config.online.batch_nodes, &mut sample_rng);
                if batch.is_empty() {
                    break;
                }
                components.learner.train_step(&batch, &mut step_rng)?
            };
            components.memory.report_losses(&report.node_losses);
            final_loss = Some(report.loss);
            steps += 1;
        }
    }
    bar.finish_and_clear();
    events.flush().map_err(|e| Error::io(&events_path, e))?;
    let seconds = started.elapsed().as_secs_f64();
    Ok(StreamOutcome {
        report: StreamReport {
            train_frames: train.len(),
            frames_without_supervision: without_supervision,
            nodes_offered: offered,
            learner_steps: steps,
            final_loss,
            seconds,
            frames_per_second: if seconds > 0.0 { train.len() as f64 / seconds } else { 0.0 },
        },
        annotation: has_annotation_truth.then(|| annotation.finish()),
    })
}

type Evaluation = (imost_core::metrics::BinaryMetrics, Vec<SceneMetrics>);

fn evaluate(config: &PipelineConfig, walk: &Walk, components: &Components, options: &RunOptions) -> Result<Evaluation> {
    let test: Vec<_> = walk.test_frames().collect();
    let overlays = options.out.join("overlays");
    if config.eval.overlays_per_scene > 0 && !test.is_empty() {
        fs::create_dir_all(&overlays).map_err(|e| Error::io(&overlays, e))?;
    }
    let mut overall = MetricsAccumulator::new();
    let mut per_scene: Vec<(String, usize, MetricsAccumulator)> =
        walk.scenes().into_iter().map(|s| (s, 0, MetricsAccumulator::new())).collect();
    let bar = progress_bar(test.len(), "evaluate", options.quiet);
    for frame in test {
        bar.inc(1);
        let Some(truth) = walk.load_mask(frame)? else {
            continue;
        };
        let image = walk.load_image(frame)?;
        let features = components.extractor.extract(&image)?;
        let prediction = components.learner.predict(&features)?;
        overall.push(prediction.values(), truth.labels())?;
        if let Some((_, count, acc)) = per_scene.iter_mut().find(|(s, _, _)| *s == frame.scene) {
            acc.push(prediction.values(), truth.labels())?;
            if *count < config.eval.overlays_per_scene {
                let name = format!("{}_{:06}.png", sanitise(&frame.scene), frame.index);
                write_overlay(&overlays.join(name), &image, &truth, &prediction)?;
            }
            *count += 1;
        }
    }
    bar.finish_and_clear();
    let per_scene = per_scene
        .into_iter()
        .filter(|(_, count, _)| *count > 0)
        .map(|(scene, test_frames, acc)| SceneMetrics { scene, test_frames, metrics: acc.finish() })
        .collect();
    Ok((overall.finish(), per_scene))
}

/// A scene label as a file-name part.
fn sanitise(scene: &str) -> String {
    scene.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

/// Writes the resolved configuration beside the results, for provenance.
pub fn write_config_copy(out: &Path, text: &str) -> Result<()> {
    fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    write_atomically(&out.join("config.toml"), text.as_bytes())
}

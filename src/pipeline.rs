//! The online loop (paper Fig. 2) and the evaluation after it.
//!
//! For each train frame in stream order: features → footprint prompts (eq. 1) →
//! annotation → image node N(F, M, V) → memory insert → K learner steps on batches the
//! memory samples, with per-node losses fed back. Then every test frame is predicted
//! and scored against its ground truth, overall and per scene. With `eval.continual`
//! the test frames of every scene are also scored after each stage, a contiguous run of
//! one scene's train frames (the paper's scene-by-scene protocol, with a scene the walk
//! returns to scored at each visit), which gives the accuracy matrix.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use imost_core::config::{Components, PipelineConfig};
use imost_core::footprint::{FootprintParams, project_footprints};
use imost_core::init::{SeededRng, rng_for};
use imost_core::metrics::{BinaryMetrics, ContinualMetrics, MetricsAccumulator};
use imost_core::node::{NodeStats, PixelSamples};
use imost_core::walk::{Frame, Walk};
use imost_core::{
    Annotator, Error, FeatureExtractor, FeatureMap, ImageNode, Label, Learner, Mask, Memory, Pose, RefineGuide,
    Refiner, Result, ScoreMap,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::checkpoint::{self, StreamState};
use crate::overlay::write_overlay;
use crate::report::{
    AnnotationCounts, MemoryReport, RunReport, SceneMetrics, SelfCheck, SelfCheckScene, StageSeconds, StreamReport,
    write_atomically,
};

/// How a run reports progress and where it writes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Folder for `metrics.json`, `events.jsonl`, `learner.safetensors` and `overlays/`.
    pub out: PathBuf,
    /// No progress bars.
    pub quiet: bool,
    /// Save a checkpoint after every this many train frames.
    pub checkpoint_every: Option<usize>,
    /// Go on from the checkpoint in `out`, if there is one.
    pub resume: bool,
}

/// Runs `config` on `walk`: streams, learns, evaluates, and writes the results to
/// `options.out`. Returns what `metrics.json` holds.
pub fn run(config: &PipelineConfig, walk: &Walk, options: &RunOptions) -> Result<RunReport> {
    let mut components = config.build()?;
    fs::create_dir_all(&options.out).map_err(|e| Error::io(&options.out, e))?;
    let test_set = TestSet::load(walk, &components, options.quiet)?;
    let stream = stream(config, walk, &mut components, &test_set, options)?;
    let (overall, per_scene) = evaluate(config, walk, &components, &test_set, options)?;
    let self_check = if self_checking(config, &test_set) { Some(self_check(config, walk, &components)?) } else { None };
    let continual = (config.eval.continual && !test_set.frames.is_empty()).then(|| {
        let mut rows = stream.stage_rows;
        rows.push(per_scene.iter().map(|s| s.metrics.clone()).collect());
        let mut stages = stream.stages;
        let mut ends = stream.stage_ends;
        // The last stage ends with the stream: its row is the final evaluation.
        if let Some(last) = stream.last_stage {
            stages.push(last);
            ends.push(stream.report.train_frames);
        }
        ContinualMetrics::new(stages, ends, test_set.scenes.clone(), &rows)
    });
    let weights = options.out.join("learner.safetensors");
    components.learner.save(&weights)?;
    let report = RunReport {
        config: config.name.clone(),
        walk: walk.meta.name.clone(),
        seed: config.seed,
        overall,
        per_scene,
        annotation: stream.annotation,
        annotation_per_scene: stream.annotation_per_scene,
        memory: MemoryReport {
            nodes: components.memory.len(),
            bytes: components.memory.memory_bytes(),
            clusters: components.memory.clusters(),
        },
        stream: stream.report,
        continual,
        self_check,
    };
    report.write_json(&options.out.join("metrics.json"))?;
    // The run is complete: its checkpoint would only redo the end of it.
    let checkpoint = checkpoint::folder(&options.out);
    if options.checkpoint_every.is_some() && checkpoint.exists() {
        fs::remove_dir_all(&checkpoint).map_err(|e| Error::io(&checkpoint, e))?;
    }
    Ok(report)
}

/// Whether the run holds stretches out for the self-check: only on a walk with no
/// labelled test frames, and only when `eval.holdout_every` is not 0.
fn self_checking(config: &PipelineConfig, test_set: &TestSet) -> bool {
    test_set.frames.is_empty() && config.eval.holdout_every > 0 && config.eval.holdout_frames > 0
}

/// The self-check: the learner's (refined) prediction on every held-out train frame,
/// against the footprints the robot left there (eq. 1's projection of its later poses).
fn self_check(config: &PipelineConfig, walk: &Walk, components: &Components) -> Result<SelfCheck> {
    let train: Vec<&Frame> = walk.train_frames().collect();
    let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
    let params = FootprintParams { d_max_m: config.online.d_max_m, footprint_width_m: walk.meta.footprint_width_m };
    let meta = &walk.meta;
    let mut per_scene: Vec<(SelfCheckScene, usize, f64)> = Vec::new(); // (scene, points inside, image share sum)
    for (i, frame) in train.iter().enumerate().filter(|(i, _)| config.eval.is_held_out(*i)) {
        let image = walk.load_image(frame)?;
        let features = components.extractor.extract(&image)?;
        let scores = components.learner.predict(&features)?;
        let scores = match &components.refiner {
            Some(refiner) => refiner.refine(&refiner.guide(&image, &features)?, &scores)?,
            None => scores,
        };
        let prompts =
            project_footprints(&meta.camera, &meta.base_from_camera, &meta.base_from_footprint, &poses, i, &params);
        let swath = prompts.swath.labels();
        if swath.len() != scores.values().len() {
            return Err(Error::shape("self-check swath", scores.values().len(), swath.len()));
        }
        let footprint = swath.iter().filter(|l| **l == Label::Traversable).count();
        let inside = swath.iter().zip(scores.values()).filter(|(l, v)| **l == Label::Traversable && **v >= 0.5).count();
        let share = scores.values().iter().filter(|v| **v >= 0.5).count() as f64 / scores.values().len().max(1) as f64;
        let at_scene = match per_scene.iter().position(|(s, _, _)| s.scene == frame.scene) {
            Some(at) => at,
            None => {
                let empty = SelfCheckScene {
                    scene: frame.scene.clone(),
                    held_out_frames: 0,
                    footprint_pixels: 0,
                    footprints_predicted_traversable: None,
                    image_predicted_traversable: None,
                };
                per_scene.push((empty, 0, 0.0));
                per_scene.len() - 1
            }
        };
        let (scene, points_inside, share_sum) = &mut per_scene[at_scene];
        scene.held_out_frames += 1;
        scene.footprint_pixels += footprint;
        *points_inside += inside;
        *share_sum += share;
    }
    let per_scene = per_scene
        .into_iter()
        .map(|(mut scene, inside, share_sum)| {
            scene.footprints_predicted_traversable =
                (scene.footprint_pixels > 0).then(|| inside as f64 / scene.footprint_pixels as f64);
            scene.image_predicted_traversable = Some(share_sum / scene.held_out_frames as f64);
            scene
        })
        .collect();
    Ok(SelfCheck { holdout_every: config.eval.holdout_every, holdout_frames: config.eval.holdout_frames, per_scene })
}

/// Test frames' features are kept in memory up to this many bytes (the continual
/// protocol scores them once per scene); beyond it they are extracted again each time.
const FEATURE_CACHE_BYTES: usize = 1 << 30;

/// The labelled test frames, loaded once.
struct TestSet<'w> {
    /// The scenes that have labelled test frames, in the walk's order.
    scenes: Vec<String>,
    frames: Vec<TestFrame<'w>>,
}

struct TestFrame<'w> {
    frame: &'w Frame,
    /// Index into `TestSet::scenes`.
    column: usize,
    truth: Mask,
    /// Features and the refiner's guide, kept for the repeated scoring (within the cache budget).
    cached: Option<(FeatureMap, Option<RefineGuide>)>,
}

/// What turns a test image into its prediction: the extractor, the learner as it is now,
/// and the optional refiner.
#[derive(Clone, Copy)]
struct Predictor<'a> {
    extractor: &'a dyn FeatureExtractor,
    learner: &'a dyn Learner,
    refiner: Option<&'a dyn Refiner>,
}

impl<'w> TestSet<'w> {
    fn load(walk: &'w Walk, components: &Components, quiet: bool) -> Result<Self> {
        let test: Vec<&Frame> = walk.test_frames().collect();
        let bar = progress_bar(test.len(), "test set", quiet);
        let mut frames = Vec::new();
        let mut cached_bytes = 0usize;
        for frame in test {
            bar.inc(1);
            let Some(truth) = walk.load_mask(frame)? else {
                continue;
            };
            let image = walk.load_image(frame)?;
            let features = components.extractor.extract(&image)?;
            cached_bytes += std::mem::size_of_val(features.data());
            let cached = if cached_bytes <= FEATURE_CACHE_BYTES {
                let guide = components.refiner.as_ref().map(|r| r.guide(&image, &features)).transpose()?;
                Some((features, guide))
            } else {
                None
            };
            frames.push(TestFrame { frame, column: 0, truth, cached });
        }
        bar.finish_and_clear();
        // Columns in the walk's scene order, whatever order the test frames come in.
        let scenes: Vec<String> =
            walk.scenes().into_iter().filter(|s| frames.iter().any(|t| t.frame.scene == *s)).collect();
        for test in &mut frames {
            test.column = scenes.iter().position(|s| *s == test.frame.scene).unwrap_or_default();
        }
        Ok(Self { scenes, frames })
    }

    /// The current learner's (refined) prediction on `test`, from cached or freshly
    /// extracted features.
    fn predict(&self, walk: &Walk, predictor: Predictor, test: &TestFrame) -> Result<ScoreMap> {
        let fresh;
        let (features, guide) = match &test.cached {
            Some((features, guide)) => (features, guide.as_ref()),
            None => {
                let image = walk.load_image(test.frame)?;
                let features = predictor.extractor.extract(&image)?;
                let guide = predictor.refiner.map(|r| r.guide(&image, &features)).transpose()?;
                fresh = (features, guide);
                (&fresh.0, fresh.1.as_ref())
            }
        };
        let scores = predictor.learner.predict(features)?;
        match (predictor.refiner, guide) {
            (Some(refiner), Some(guide)) => refiner.refine(guide, &scores),
            _ => Ok(scores),
        }
    }

    /// One accumulator per scene (column) of the current learner's predictions.
    fn score(&self, walk: &Walk, predictor: Predictor) -> Result<Vec<MetricsAccumulator>> {
        let mut columns = vec![MetricsAccumulator::new(); self.scenes.len()];
        for test in &self.frames {
            let prediction = self.predict(walk, predictor, test)?;
            columns[test.column].push(prediction.values(), test.truth.labels())?;
        }
        Ok(columns)
    }
}

struct StreamOutcome {
    report: StreamReport,
    annotation: Option<BinaryMetrics>,
    annotation_per_scene: Vec<AnnotationCounts>,
    /// Stages scored during the stream (all but the last), their ends and their rows.
    stages: Vec<String>,
    stage_ends: Vec<usize>,
    stage_rows: Vec<Vec<BinaryMetrics>>,
    /// The scene of the stage that ends with the stream.
    last_stage: Option<String>,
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

/// Train frames prepared ahead of the learner: enough to hide an uneven frame, few
/// enough that their feature maps stay small beside the memory.
const PREPARE_AHEAD: usize = 2;

fn predictor(components: &Components) -> Predictor<'_> {
    Predictor {
        extractor: &*components.extractor,
        learner: &*components.learner,
        refiner: components.refiner.as_deref(),
    }
}

/// One train frame's features and mask, made on the preparing thread. Nothing in it
/// depends on the learner, so preparing ahead changes no number.
struct PreparedFrame {
    features: FeatureMap,
    mask: Mask,
    truth: Option<Mask>,
    extract_seconds: f64,
    annotate_seconds: f64,
}

/// What the preparing thread needs of the run: the walk, the poses and the two
/// components that never learn.
struct Preparer<'a> {
    walk: &'a Walk,
    train: &'a [&'a Frame],
    poses: &'a [Pose],
    params: FootprintParams,
    extractor: &'a dyn FeatureExtractor,
    annotator: &'a dyn Annotator,
}

impl Preparer<'_> {
    /// Features (paper Sec. III-A), footprint prompts (eq. 1) and the annotator's mask
    /// (Sec. III-B) of train frame `i`.
    fn prepare(&self, i: usize) -> Result<PreparedFrame> {
        let (frame, meta) = (self.train[i], &self.walk.meta);
        let started = Instant::now();
        let image = self.walk.load_image(frame)?;
        let features = self.extractor.extract(&image)?;
        let extracted = Instant::now();
        let prompts = project_footprints(
            &meta.camera,
            &meta.base_from_camera,
            &meta.base_from_footprint,
            self.poses,
            i,
            &self.params,
        );
        let mask = self.annotator.annotate(&image, &features, &prompts)?;
        let truth = self.walk.load_mask(frame)?;
        Ok(PreparedFrame {
            features,
            mask,
            truth,
            extract_seconds: (extracted - started).as_secs_f64(),
            annotate_seconds: extracted.elapsed().as_secs_f64(),
        })
    }

    /// Prepares the train frames from `start` on, in order, into `sender`, stopping at
    /// the first error (which is sent) or when the learner's side hangs up.
    fn run(&self, start: usize, sender: &mpsc::SyncSender<Result<PreparedFrame>>) {
        for i in start..self.train.len() {
            let prepared = self.prepare(i);
            let failed = prepared.is_err();
            if sender.send(prepared).is_err() || failed {
                return;
            }
        }
    }
}

fn stream(
    config: &PipelineConfig,
    walk: &Walk,
    components: &mut Components,
    test_set: &TestSet,
    options: &RunOptions,
) -> Result<StreamOutcome> {
    let train: Vec<&Frame> = walk.train_frames().collect();
    let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
    let preparer = Preparer {
        walk,
        train: &train,
        poses: &poses,
        params: FootprintParams { d_max_m: config.online.d_max_m, footprint_width_m: walk.meta.footprint_width_m },
        extractor: &*components.extractor,
        annotator: &*components.annotator,
    };
    let refiner = components.refiner.as_deref();
    let (memory, learner) = (&mut components.memory, &mut components.learner);
    // The learner's small matrices gain nothing from threads, and in the shared rayon
    // pool its GEMMs would queue behind the extractor's jobs: it gets a pool of its own.
    let learner_pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .thread_name(|_| "imost-learn".to_owned())
        .build()
        .map_err(|e| Error::InvalidInput(format!("cannot start the learner's thread: {e}")))?;
    let identity = checkpoint::Identity::of(
        &serde_json::to_string(config).map_err(|e| Error::InvalidInput(format!("cannot encode the config: {e}")))?,
        walk,
    )?;
    let restored = if options.resume {
        checkpoint::load(&options.out, &identity, memory.as_mut(), learner.as_mut())?
    } else {
        None
    };
    let mut learning = Learning::new(config, options, restored.as_ref().map_or(0, |(state, _)| state.events_bytes))?;
    let (mut stages, mut stage_ends, mut stage_rows) = (Vec::new(), Vec::new(), Vec::new());
    let (mut start, mut seconds_before) = (0, 0.0);
    if let Some((state, annotation)) = restored {
        start = state.position;
        seconds_before = state.seconds;
        learning.restore(&state, annotation);
        (stages, stage_ends, stage_rows) = (state.stages, state.stage_ends, state.stage_rows);
    }
    // Feature extraction and annotation of the next frames run on their own thread,
    // beside the learner's steps on this one (paper Fig. 2's stages as a pipeline).
    std::thread::scope(|scope| {
        let (sender, prepared) = mpsc::sync_channel(PREPARE_AHEAD);
        let preparer = &preparer;
        std::thread::Builder::new()
            .name("imost-prepare".to_owned())
            .spawn_scoped(scope, move || preparer.run(start, &sender))
            .map_err(|e| Error::io(&options.out, e))?;
        let mut evaluation_seconds = 0.0;
        // A stage is a contiguous run of one scene's train frames: a scene the walk comes
        // back to gets a stage at each visit, so what is forgotten between them is measured.
        let stage_end: Vec<bool> =
            (0..train.len()).map(|i| train.get(i + 1).is_none_or(|next| next.scene != train[i].scene)).collect();
        let continual = config.eval.continual && !test_set.frames.is_empty();
        let holding_out = self_checking(config, test_set);
        let bar = progress_bar(train.len(), "stream", options.quiet);
        let started = Instant::now();
        bar.set_position(start as u64);
        for (i, frame) in train.iter().enumerate().skip(start) {
            let next = prepared
                .recv()
                .map_err(|_| Error::InvalidInput("the feature and annotation thread stopped".to_owned()))??;
            if i > 0 {
                learning.travel_m += (poses[i].translation.vector - poses[i - 1].translation.vector).norm();
            }
            // A held-out stretch of the self-check is seen, never learnt from.
            if !(holding_out && config.eval.is_held_out(i)) {
                learner_pool.install(|| learning.learn(frame, next, memory.as_mut(), learner.as_mut()))?;
            }
            bar.inc(1);
            // The last stage's row is the final evaluation, scored after the stream.
            if continual && stage_end[i] && i + 1 < train.len() {
                let scoring = Instant::now();
                let row: Vec<BinaryMetrics> = test_set
                    .score(walk, Predictor { extractor: preparer.extractor, learner: learner.as_ref(), refiner })?
                    .iter()
                    .map(MetricsAccumulator::finish)
                    .collect();
                evaluation_seconds += scoring.elapsed().as_secs_f64();
                stages.push(frame.scene.clone());
                stage_ends.push(i + 1);
                stage_rows.push(row);
            }
            if options.checkpoint_every.is_some_and(|n| n > 0 && (i + 1) % n == 0) && i + 1 < train.len() {
                let scoring = Instant::now();
                let state = learning.state(
                    i + 1,
                    (stages.clone(), stage_ends.clone(), stage_rows.clone()),
                    seconds_before + started.elapsed().as_secs_f64() - evaluation_seconds,
                )?;
                checkpoint::save(
                    &options.out,
                    &identity,
                    &state,
                    memory.as_ref(),
                    learner.as_ref(),
                    &learning.annotation,
                )?;
                evaluation_seconds += scoring.elapsed().as_secs_f64();
            }
        }
        bar.finish_and_clear();
        // The online loop's own time: the stage evaluations and checkpoints are not part of it.
        let seconds = (seconds_before + started.elapsed().as_secs_f64() - evaluation_seconds).max(0.0);
        Ok(StreamOutcome {
            annotation: learning.has_annotation_truth.then(|| learning.annotation.finish()),
            annotation_per_scene: learning.annotation_per_scene.clone(),
            report: learning.finish(train.len(), seconds)?,
            stages,
            stage_ends,
            stage_rows,
            last_stage: train.last().map(|f| f.scene.clone()),
        })
    })
}

/// The learner's side of the online loop: nodes, memory, learner steps and counters.
struct Learning<'c> {
    online: &'c imost_core::config::OnlineConfig,
    node_rng: SeededRng,
    sample_rng: SeededRng,
    step_rng: SeededRng,
    events_path: PathBuf,
    events: std::io::BufWriter<fs::File>,
    annotation: MetricsAccumulator,
    annotation_per_scene: Vec<AnnotationCounts>,
    has_annotation_truth: bool,
    without_supervision: usize,
    offered: usize,
    steps: usize,
    final_loss: Option<f32>,
    travel_m: f64,
    stage_seconds: StageSeconds,
}

impl<'c> Learning<'c> {
    /// A fresh learner side whose `events.jsonl` keeps its first `events_bytes` (those
    /// of the checkpoint it resumes from; 0 for a fresh start, or a resume without one).
    fn new(config: &'c PipelineConfig, options: &RunOptions, events_bytes: u64) -> Result<Self> {
        let events_path = options.out.join("events.jsonl");
        let mut file = fs::OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(false)
            .open(&events_path)
            .map_err(|e| Error::io(&events_path, e))?;
        file.set_len(events_bytes).map_err(|e| Error::io(&events_path, e))?;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0)).map_err(|e| Error::io(&events_path, e))?;
        let events = std::io::BufWriter::new(file);
        Ok(Self {
            online: &config.online,
            node_rng: rng_for(config.seed, "node.pixels"),
            sample_rng: rng_for(config.seed, "memory.sample"),
            step_rng: rng_for(config.seed, "learner.step"),
            events_path,
            events,
            annotation: MetricsAccumulator::new(),
            annotation_per_scene: Vec::new(),
            has_annotation_truth: false,
            without_supervision: 0,
            offered: 0,
            steps: 0,
            final_loss: None,
            travel_m: 0.0,
            stage_seconds: StageSeconds::default(),
        })
    }

    /// One train frame: its image node N(F, M, V) into the memory (Sec. III-C), then K
    /// learner steps on batches the memory samples, with per-node losses fed back.
    fn learn(
        &mut self,
        frame: &Frame,
        prepared: PreparedFrame,
        memory: &mut dyn Memory,
        learner: &mut dyn Learner,
    ) -> Result<()> {
        let started = Instant::now();
        self.stage_seconds.extract += prepared.extract_seconds;
        self.stage_seconds.annotate += prepared.annotate_seconds;
        let PreparedFrame { features, mask, truth, .. } = prepared;
        if let Some(truth) = truth {
            let scores: Vec<f32> =
                mask.labels().iter().map(|l| f32::from(u8::from(*l == Label::Traversable))).collect();
            self.annotation.push(&scores, truth.labels())?;
            self.has_annotation_truth = true;
            let at = match self.annotation_per_scene.iter().position(|c| c.scene == frame.scene) {
                Some(at) => at,
                None => {
                    self.annotation_per_scene
                        .push(AnnotationCounts { scene: frame.scene.clone(), ..Default::default() });
                    self.annotation_per_scene.len() - 1
                }
            };
            self.annotation_per_scene[at].add(mask.labels(), truth.labels());
        }
        if mask.count(Label::Traversable) < self.online.min_traversable_pixels {
            self.without_supervision += 1;
            self.stage_seconds.learn += started.elapsed().as_secs_f64();
            return Ok(());
        }
        let node = ImageNode {
            id: frame.index,
            scene: frame.scene.clone(),
            world_from_base: frame.world_from_base,
            travel_m: self.travel_m,
            stats: NodeStats::of_traversable(&features, &mask)?,
            samples: PixelSamples::draw(&features, &mask, self.online.pixels_per_node, &mut self.node_rng)?,
        };
        drop(features);
        self.offered += 1;
        for event in memory.insert(node) {
            let line = serde_json::json!({ "frame": frame.index, "event": event });
            writeln!(self.events, "{line}").map_err(|e| Error::io(&self.events_path, e))?;
        }
        for _ in 0..self.online.steps_per_frame {
            let report = {
                let batch = memory.sample(self.online.batch_nodes, &mut self.sample_rng);
                if batch.is_empty() {
                    break;
                }
                learner.train_step(&batch, &mut self.step_rng)?
            };
            memory.report_losses(&report.node_losses);
            self.final_loss = Some(report.loss);
            self.steps += 1;
        }
        self.stage_seconds.learn += started.elapsed().as_secs_f64();
        Ok(())
    }

    /// The state a checkpoint saves, after `position` train frames; flushes the events.
    fn state(
        &mut self,
        position: usize,
        (stages, stage_ends, stage_rows): (Vec<String>, Vec<usize>, Vec<Vec<BinaryMetrics>>),
        seconds: f64,
    ) -> Result<StreamState> {
        self.events.flush().map_err(|e| Error::io(&self.events_path, e))?;
        let file = self.events.get_ref();
        file.sync_all().map_err(|e| Error::io(&self.events_path, e))?;
        let events_bytes = file.metadata().map_err(|e| Error::io(&self.events_path, e))?.len();
        Ok(StreamState {
            position,
            without_supervision: self.without_supervision,
            offered: self.offered,
            steps: self.steps,
            final_loss: self.final_loss,
            travel_m: self.travel_m,
            has_annotation_truth: self.has_annotation_truth,
            annotation_per_scene: self.annotation_per_scene.clone(),
            node_rng: self.node_rng.clone(),
            sample_rng: self.sample_rng.clone(),
            step_rng: self.step_rng.clone(),
            stages,
            stage_ends,
            stage_rows,
            seconds,
            events_bytes,
        })
    }

    /// Takes up a checkpoint's counters, RNG states and annotation pixels.
    fn restore(&mut self, state: &StreamState, annotation: MetricsAccumulator) {
        self.without_supervision = state.without_supervision;
        self.offered = state.offered;
        self.steps = state.steps;
        self.final_loss = state.final_loss;
        self.travel_m = state.travel_m;
        self.has_annotation_truth = state.has_annotation_truth;
        self.annotation_per_scene = state.annotation_per_scene.clone();
        self.node_rng = state.node_rng.clone();
        self.sample_rng = state.sample_rng.clone();
        self.step_rng = state.step_rng.clone();
        self.annotation = annotation;
    }

    fn finish(mut self, train_frames: usize, seconds: f64) -> Result<StreamReport> {
        self.events.flush().map_err(|e| Error::io(&self.events_path, e))?;
        Ok(StreamReport {
            train_frames,
            frames_without_supervision: self.without_supervision,
            nodes_offered: self.offered,
            learner_steps: self.steps,
            final_loss: self.final_loss,
            seconds,
            frames_per_second: if seconds > 0.0 { train_frames as f64 / seconds } else { 0.0 },
            stage_seconds: self.stage_seconds,
        })
    }
}

type Evaluation = (BinaryMetrics, Vec<SceneMetrics>);

/// The final evaluation: overall, per scene, and the overlays.
fn evaluate(
    config: &PipelineConfig,
    walk: &Walk,
    components: &Components,
    test_set: &TestSet,
    options: &RunOptions,
) -> Result<Evaluation> {
    let overlays = options.out.join("overlays");
    if config.eval.overlays_per_scene > 0 && !test_set.frames.is_empty() {
        fs::create_dir_all(&overlays).map_err(|e| Error::io(&overlays, e))?;
    }
    let mut columns = vec![(0usize, MetricsAccumulator::new()); test_set.scenes.len()];
    let bar = progress_bar(test_set.frames.len(), "evaluate", options.quiet);
    for test in &test_set.frames {
        bar.inc(1);
        let prediction = test_set.predict(walk, predictor(components), test)?;
        let (count, acc) = &mut columns[test.column];
        acc.push(prediction.values(), test.truth.labels())?;
        if *count < config.eval.overlays_per_scene {
            let name = format!("{}_{:06}.png", sanitise(&test.frame.scene), test.frame.index);
            write_overlay(&overlays.join(name), &walk.load_image(test.frame)?, &test.truth, &prediction)?;
        }
        *count += 1;
    }
    bar.finish_and_clear();
    let mut overall = MetricsAccumulator::new();
    let per_scene = test_set
        .scenes
        .iter()
        .zip(&columns)
        .map(|(scene, (test_frames, acc))| {
            overall.extend(acc);
            SceneMetrics { scene: scene.clone(), test_frames: *test_frames, metrics: acc.finish() }
        })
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

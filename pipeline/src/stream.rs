//! The online loop (paper Fig. 2) and the evaluation after it.
//!
//! For each train frame in stream order: features → footprint prompts (eq. 1) →
//! annotation → image node N(F, M, V) → memory insert → K learner steps on batches the
//! memory samples, with per-node losses fed back. Then every test frame is predicted
//! and scored against its ground truth, overall and per scene. With `eval.continual`
//! the test frames of every scene are also scored after each stage, a contiguous run of
//! one scene's train frames (the paper's scene-by-scene protocol, with a scene the walk
//! returns to scored at each visit), which gives the accuracy matrix.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use imost_core::confidence::{self, Calibration, Ramp};
use imost_core::config::{Components, PipelineConfig};
use imost_core::footprint::{FootprintParams, project_footprints};
use imost_core::init::rng_for;
use imost_core::metrics::{
    BinaryMetrics, Confusion, ContinualMetrics, DECISION_THRESHOLD, MetricsAccumulator, best_image_threshold,
};
use imost_core::resolution::ResolutionConfig;
use imost_core::walk::{Frame, Walk};
use imost_core::{
    Error, FeatureExtractor, FeatureMap, Label, Learner, Mask, Memory, Pose, RefineGuide, Refiner, Result, RgbImage,
    ScoreMap,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::checkpoint::{self};
use crate::decision::SceneDecision;
use crate::overlay::write_overlay;
use crate::report::{
    AnnotationCounts, ConfidenceReport, LookAtReport, MemoryReport, OneClassReport, OneClassShare, RunReport,
    SceneCeiling, SceneMetrics, SelfCheck, SelfCheckScene, StreamReport, ThresholdCeiling, UnknownReport,
    UnknownShares, write_atomically,
};
use crate::resolution::Sizes;
use crate::session::{Incoming, Learning, Position, Session, SessionOptions};
use crate::visual_log::{SharedLog, TestPrediction, with_log};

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
    /// Write every this many train frames' annotation into `out/annotations/`.
    pub annotations_every: Option<usize>,
    /// Unlabelled images to predict after training, drawn into `out/look-at/` with both
    /// maps (`--look-at`): a person's check of the run on real pictures.
    pub look_at: Vec<PathBuf>,
    /// Hand every train frame learnt from, and the test frames' predictions after each
    /// stage, to this visual log (`--rerun`).
    pub log: Option<SharedLog>,
}

impl RunOptions {
    /// A quiet run into `out`: no checkpoints, no resume, no annotation images, nothing to
    /// look at.
    pub fn quiet(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            quiet: true,
            checkpoint_every: None,
            resume: false,
            annotations_every: None,
            look_at: Vec::new(),
            log: None,
        }
    }
}

/// Runs `config` on `walk`: streams, learns, evaluates, and writes the results to
/// `options.out`. Returns what `metrics.json` holds.
pub fn run(config: &PipelineConfig, walk: &Walk, options: &RunOptions) -> Result<RunReport> {
    check_runnable(config, walk)?;
    // Decoded first: a bad picture is refused before the stream, not after it.
    let pictures = load_pictures(&options.look_at, &walk.meta.camera)?;
    let components = config.build()?;
    fs::create_dir_all(&options.out).map_err(|e| Error::io(&options.out, e))?;
    let test_set = TestSet::load(walk, &components, &config.resolution, options.quiet)?;
    let (stream, components) = stream(config, walk, components, &test_set, options)?;
    let calibration = calibrate(config, components.memory.as_ref(), components.learner.as_ref())?;
    let decision = decide(config, components.memory.as_ref(), components.learner.as_ref(), calibration)?;
    let decision = decision.as_ref();
    // What was learnt is saved before the evaluation, so a failure there loses none of it.
    let weights = options.out.join("learner.safetensors");
    components.learner.save(&weights)?;
    crate::predict::PredictorState { config: config.name.clone(), calibration }.write(&options.out)?;
    let last = walk.train_frames().enumerate().last();
    let (overall, per_scene, confidence, threshold_ceiling) =
        evaluate(config, walk, &components, calibration, decision, &test_set, options, last)?;
    let unknown = probe(config, walk, &components, calibration, decision, options)?;
    let one_class = one_class_views(config, walk, &components, calibration, decision, &test_set)?;
    let look_at = look_at(config, &pictures, &components, calibration, decision, options)?;
    let self_check = if self_checking(config, &test_set) {
        Some(self_check(config, walk, &components, calibration, decision)?)
    } else {
        None
    };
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
        confidence,
        unknown,
        one_class,
        threshold_ceiling,
        look_at,
    };
    report.write_json(&options.out.join("metrics.json"))?;
    if let Some(log) = &options.log {
        with_log(log, |log| log.finish())?;
    }
    // The run is complete: its checkpoint would only redo the end of it.
    if options.checkpoint_every.is_some() {
        checkpoint::discard(&options.out)?;
    }
    Ok(report)
}

/// Refuses, before anything is written, a walk the run could neither learn from nor
/// score: no frames at all, no train frames, or no test frames while the self-check is
/// off (such runs used to exit 0 with empty metrics).
pub fn check_runnable(config: &PipelineConfig, walk: &Walk) -> Result<()> {
    let frames_csv = walk.root().join("frames.csv");
    let problem = if walk.frames.is_empty() {
        "the walk has no frames (a header and no rows)"
    } else if walk.train_frames().next().is_none() {
        "the walk has no train frames (split `train`): nothing to learn from"
    } else if walk.test_frames().next().is_none() && !config.eval.self_check_on() {
        "the walk has no test frames (split `test`) and the self-check is off (eval.holdout_every or \
         eval.holdout_frames is 0): nothing to score"
    } else {
        return Ok(());
    };
    Err(Error::parse(frames_csv, None, None, problem))
}

/// Whether the run holds stretches out for the self-check: only on a walk with no
/// labelled test frames, and only when `eval.holdout_every` is not 0.
fn self_checking(config: &PipelineConfig, test_set: &TestSet) -> bool {
    test_set.frames.is_empty() && config.eval.self_check_on()
}

/// The self-check: the map the run reports (the learner's refined prediction, gated when
/// the config gates) on every held-out train frame, against the footprints the robot
/// left there (eq. 1's projection of its later poses).
fn self_check(
    config: &PipelineConfig,
    walk: &Walk,
    components: &Components,
    calibration: Option<Calibration>,
    decision: Option<&SceneDecision>,
) -> Result<SelfCheck> {
    let gate = calibration.filter(|_| config.confidence.gate).map(|c| Gate::of(c, config));
    let train: Vec<&Frame> = walk.train_frames().collect();
    let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
    let params = FootprintParams { d_max_m: config.online.d_max_m, footprint_width_m: walk.meta.footprint_width_m };
    let meta = &walk.meta;
    let mut per_scene: Vec<(SelfCheckScene, usize, f64)> = Vec::new(); // (scene, points inside, image share sum)
    for (i, frame) in train.iter().enumerate().filter(|(i, _)| config.eval.is_held_out(*i)) {
        let image = walk.load_image(frame)?;
        let maps = image_maps(predictor(components, decision, config.resolution), &image, gate)?;
        let scores = match maps.confidence {
            Some((_, gated)) => gated,
            None => maps.traversability,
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
    /// Probe frames: the pixels no train frame shows.
    novel: Option<Vec<bool>>,
    /// Features and the refiner's guide, kept for the repeated scoring (within the cache budget).
    cached: Option<(FeatureMap, Option<RefineGuide>)>,
}

/// What turns a test image into its prediction: the extractor, the learner as it is now,
/// the optional refiner and, when the run gates by confidence, the calibration to gate with.
#[derive(Clone, Copy)]
pub(crate) struct Predictor<'a> {
    pub(crate) extractor: &'a dyn FeatureExtractor,
    pub(crate) learner: &'a dyn Learner,
    pub(crate) refiner: Option<&'a dyn Refiner>,
    pub(crate) gate: Option<Gate>,
    /// Each image's threshold, when the config's rule is not the fixed 0.5.
    pub(crate) decision: Option<&'a SceneDecision>,
    /// The size the extractor, learner and refiner work at.
    pub(crate) resolution: ResolutionConfig,
}

/// The calibration of the confidence map and its ramp.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Gate {
    calibration: Calibration,
    ramp: Ramp,
}

impl Gate {
    pub(crate) fn of(calibration: Calibration, config: &PipelineConfig) -> Self {
        Self { calibration, ramp: config.confidence.ramp() }
    }
}

/// One test frame's maps: the (refined) traversability and, with a calibration, the
/// confidence and the (refined) traversability × confidence.
pub(crate) struct Maps {
    pub(crate) traversability: ScoreMap,
    pub(crate) confidence: Option<(ScoreMap, ScoreMap)>,
}

impl Maps {
    /// The maps at the input's size of `sizes`.
    pub(crate) fn at_input(self, sizes: &Sizes) -> Result<Self> {
        let confidence = match self.confidence {
            Some((confidence, gated)) => Some((sizes.map_to_input(confidence)?, sizes.map_to_input(gated)?)),
            None => None,
        };
        Ok(Self { traversability: sizes.map_to_input(self.traversability)?, confidence })
    }

    /// The map the run reports: the gated one when `gating` and there is one.
    pub(crate) fn reported(&self, gating: bool) -> &ScoreMap {
        match &self.confidence {
            Some((_, gated)) if gating => gated,
            _ => &self.traversability,
        }
    }

    /// The overlay: `image`, its `truth` if any, the reported map and the confidence.
    fn draw(&self, path: &Path, image: &RgbImage, truth: Option<&Mask>, gating: bool) -> Result<()> {
        write_overlay(path, image, truth, self.reported(gating), self.confidence.as_ref().map(|(c, _)| c))
    }
}

/// The maps of `image` at its size, its features and the refiner's guide made here at
/// the working size.
fn image_maps(predictor: Predictor, image: &RgbImage, gate: Option<Gate>) -> Result<Maps> {
    Ok(image_maps_timed(predictor, image, gate)?.0)
}

/// [`image_maps`], with the seconds the extractor (with the downscale) and the refiner's
/// guide took; the guide is made beside the learner's pass (see [`beside_the_guide`]), so
/// its seconds are within the wall time, not after the extractor's.
pub(crate) fn image_maps_timed(predictor: Predictor, image: &RgbImage, gate: Option<Gate>) -> Result<(Maps, f64, f64)> {
    let started = Instant::now();
    let sizes = Sizes::of(&predictor.resolution, image.width(), image.height());
    let working = sizes.image(image);
    let features = sizes.features(predictor.extractor, image, &working)?;
    let extract = started.elapsed().as_secs_f64();
    let (maps, segment) = guided_maps(predictor, &working, &features, gate)?;
    Ok((maps.at_input(&sizes)?, extract, segment))
}

/// [`maps_of`] for an image whose refiner's guide is not made yet: the guide is made
/// beside the learner's pass ([`beside_the_guide`]). Returns its own seconds too.
pub(crate) fn guided_maps(
    predictor: Predictor,
    working: &RgbImage,
    features: &FeatureMap,
    gate: Option<Gate>,
) -> Result<(Maps, f64)> {
    let (forward, guide, segment) =
        beside_the_guide(predictor.refiner, working, features, || forward(predictor, features, gate))?;
    Ok((finish(predictor, features, forward, guide.as_ref())?, segment))
}

/// `pass` (the learner's forward pass) on this thread and, with a refiner, its guide of
/// `working` on another of rayon's: the two are independent, and on two cores the
/// segmentation's time hides behind the learner's. The learner is `Send`, not `Sync`, so
/// it is the one that stays. Returns the guide's own seconds.
fn beside_the_guide<T>(
    refiner: Option<&dyn Refiner>,
    working: &RgbImage,
    features: &FeatureMap,
    pass: impl FnOnce() -> Result<T>,
) -> Result<(T, Option<RefineGuide>, f64)> {
    let Some(refiner) = refiner else {
        return Ok((pass()?, None, 0.0));
    };
    let mut guided = None;
    let passed = rayon::in_place_scope(|scope| {
        scope.spawn(|_| {
            let started = Instant::now();
            let guide = refiner.guide(working, features);
            guided = Some((guide, started.elapsed().as_secs_f64()));
        });
        pass()
    });
    let (guide, seconds) = guided.ok_or_else(|| Error::InvalidInput("the refiner's guide was not made".into()))?;
    Ok((passed?, Some(guide?), seconds))
}

/// The learner's raw maps of one image: its traversability and, with a gate, the
/// confidence of its reconstruction.
struct Forward {
    scores: ScoreMap,
    confidence: Option<ScoreMap>,
}

/// The learner's forward pass over `features` (one pass for both maps when gating).
fn forward(predictor: Predictor, features: &FeatureMap, gate: Option<Gate>) -> Result<Forward> {
    // With a ground context the learner reads it beside the features (crate::context).
    let with_context = predictor.decision.and_then(|d| d.context()).map(|context| context.apply(features));
    let features = with_context.as_ref().unwrap_or(features);
    match gate {
        Some(Gate { calibration, ramp }) => {
            let (scores, errors) = predictor.learner.predict_with_reconstruction(features)?;
            let confidence = calibration.confidence_map(&errors, ramp)?;
            Ok(Forward { scores, confidence: Some(confidence) })
        }
        None => Ok(Forward { scores: predictor.learner.predict(features)?, confidence: None }),
    }
}

/// The maps of one image's `features`: the (refined) traversability and, with `gate`,
/// the confidence and the (refined) traversability × confidence, at the features' size.
pub(crate) fn maps_of(
    predictor: Predictor,
    features: &FeatureMap,
    guide: Option<&RefineGuide>,
    gate: Option<Gate>,
) -> Result<Maps> {
    finish(predictor, features, forward(predictor, features, gate)?, guide)
}

/// The maps of [`maps_of`] from the learner's pass: the gated product, the refinement of
/// both maps and the image's threshold.
fn finish(predictor: Predictor, features: &FeatureMap, forward: Forward, guide: Option<&RefineGuide>) -> Result<Maps> {
    let refine = |scores: ScoreMap| match (predictor.refiner, guide) {
        (Some(refiner), Some(guide)) => refiner.refine(guide, &scores),
        _ => Ok(scores),
    };
    let Forward { scores, confidence } = forward;
    let gated_of = |confidence: &ScoreMap| {
        let gated: Vec<f32> = scores.values().iter().zip(confidence.values()).map(|(p, c)| p * c).collect();
        ScoreMap::new(scores.width(), scores.height(), gated)
    };
    if let Some(decision) = predictor.decision.filter(|d| d.before_refiner()) {
        // Decided on the learner's own scale, then averaged over segments.
        let gated = confidence.as_ref().map(gated_of).transpose()?;
        let (traversability, gated) = decision.decide(features, scores, gated)?;
        let gated = gated.map(refine).transpose()?;
        return Ok(Maps { traversability: refine(traversability)?, confidence: confidence.zip(gated) });
    }
    let confidence = match confidence {
        Some(confidence) => {
            let gated = refine(gated_of(&confidence)?)?;
            Some((confidence, gated))
        }
        None => None,
    };
    let traversability = refine(scores)?;
    let Some(decision) = predictor.decision else {
        return Ok(Maps { traversability, confidence });
    };
    let (confidence, gated) = match confidence {
        Some((confidence, gated)) => (Some(confidence), Some(gated)),
        None => (None, None),
    };
    let (traversability, gated) = decision.decide(features, traversability, gated)?;
    Ok(Maps { traversability, confidence: confidence.zip(gated) })
}

impl<'w> TestSet<'w> {
    /// The labelled test frames, their features cached (they are scored once per stage).
    fn load(walk: &'w Walk, components: &Components, resolution: &ResolutionConfig, quiet: bool) -> Result<Self> {
        Self::of(walk, walk.test_frames().collect(), Some((components, resolution)), quiet)
    }

    /// The labelled probe frames with their never-seen masks, scored once at the end
    /// (nothing cached).
    fn probes(walk: &'w Walk, quiet: bool) -> Result<Self> {
        Self::of(walk, walk.probe_frames().collect(), None, quiet)
    }

    /// `frames` that have ground truth; with `cache_for`, their features (within the cache
    /// budget) from its extractor and refiner, at the working size of `resolution`.
    fn of(
        walk: &'w Walk,
        chosen: Vec<&'w Frame>,
        cache_for: Option<(&Components, &ResolutionConfig)>,
        quiet: bool,
    ) -> Result<Self> {
        let bar = progress_bar(chosen.len(), "test set", quiet || cache_for.is_none());
        let mut frames = Vec::new();
        let mut cached_bytes = 0usize;
        for frame in chosen {
            bar.inc(1);
            let Some(truth) = walk.load_mask(frame)? else {
                continue;
            };
            let novel = walk.load_novel(frame)?;
            let cached = match cache_for {
                Some((components, resolution)) if cached_bytes <= FEATURE_CACHE_BYTES => {
                    let input = walk.load_image(frame)?;
                    let sizes = Sizes::of(resolution, input.width(), input.height());
                    let image = sizes.image(&input);
                    let features = sizes.features(&*components.extractor, &input, &image)?;
                    cached_bytes += std::mem::size_of_val(features.data());
                    if cached_bytes <= FEATURE_CACHE_BYTES {
                        let guide = components.refiner.as_ref().map(|r| r.guide(&image, &features)).transpose()?;
                        Some((features, guide))
                    } else {
                        None
                    }
                }
                _ => None,
            };
            frames.push(TestFrame { frame, column: 0, truth, novel, cached });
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

    /// The current learner's maps on `test`, from cached or freshly extracted features:
    /// with `gate`, the confidence and the gated prediction beside the plain one.
    fn maps(&self, walk: &Walk, predictor: Predictor, test: &TestFrame, gate: Option<Gate>) -> Result<Maps> {
        match &test.cached {
            Some((features, guide)) => maps_of(predictor, features, guide.as_ref(), gate)?
                .at_input(&Sizes::of_mask(&predictor.resolution, &test.truth)),
            None => image_maps(predictor, &walk.load_image(test.frame)?, gate),
        }
    }

    /// The prediction the run reports on `test`: gated when the predictor gates.
    fn predict(&self, walk: &Walk, predictor: Predictor, test: &TestFrame) -> Result<ScoreMap> {
        let maps = self.maps(walk, predictor, test, predictor.gate)?;
        Ok(match maps.confidence {
            Some((_, gated)) => gated,
            None => maps.traversability,
        })
    }

    /// One accumulator per scene (column) of the current learner's predictions, each
    /// prediction handed to `each` too.
    fn score(
        &self,
        walk: &Walk,
        predictor: Predictor,
        mut each: impl FnMut(&TestFrame, &ScoreMap) -> Result<()>,
    ) -> Result<Vec<MetricsAccumulator>> {
        let mut columns = vec![MetricsAccumulator::new(); self.scenes.len()];
        for test in &self.frames {
            let prediction = self.predict(walk, predictor, test)?;
            columns[test.column].push(prediction.values(), test.truth.labels())?;
            each(test, &prediction)?;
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

/// Train frames handed on ahead of the learner: enough to hide an uneven frame, few
/// enough that their feature maps stay small beside the memory.
const PREPARE_AHEAD: u64 = 2;

/// The trained `components` as a predictor, ungated, at the working size of `resolution`.
pub(crate) fn predictor<'a>(
    components: &'a Components,
    decision: Option<&'a SceneDecision>,
    resolution: ResolutionConfig,
) -> Predictor<'a> {
    Predictor {
        extractor: &*components.extractor,
        learner: &*components.learner,
        refiner: components.refiner.as_deref(),
        gate: None,
        decision,
        resolution,
    }
}

/// Each image's decision threshold on the memory and learner as they are now (see
/// [`crate::decision`]); `None` for the fixed 0.5. From a generator of its own.
pub(crate) fn decide(
    config: &PipelineConfig,
    memory: &dyn Memory,
    learner: &dyn Learner,
    calibration: Option<Calibration>,
) -> Result<Option<SceneDecision>> {
    SceneDecision::calibrate(
        &config.decision,
        memory,
        learner,
        calibration.map(|c| (c, config.confidence.ramp())),
        config.confidence.gate && calibration.is_some(),
        config.online.ground_context,
        &mut rng_for(config.seed, "decision.calibrate"),
    )
}

/// The confidence map's calibration on the memory as it is now (see
/// [`imost_core::confidence`]), from a generator of its own so no other draw moves.
pub(crate) fn calibrate(
    config: &PipelineConfig,
    memory: &dyn Memory,
    learner: &dyn Learner,
) -> Result<Option<Calibration>> {
    confidence::calibrate(
        memory,
        learner,
        config.confidence.calibration_nodes,
        &mut rng_for(config.seed, "confidence.calibrate"),
    )
}

/// The online loop on `walk`'s train frames, through a [`Session`]: each frame handed
/// to it in order, the learner looked at after each stage's last frame (the accuracy
/// matrix's rows) and at each checkpoint, with the session held at exactly that frame.
/// Gives the components back with the stream's outcome.
fn stream(
    config: &PipelineConfig,
    walk: &Walk,
    mut components: Components,
    test_set: &TestSet,
    options: &RunOptions,
) -> Result<(StreamOutcome, Components)> {
    let train: Vec<&Frame> = walk.train_frames().collect();
    let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
    let identity = checkpoint::Identity::of(
        &serde_json::to_string(config).map_err(|e| Error::InvalidInput(format!("cannot encode the config: {e}")))?,
        walk,
    )?;
    let restored = if options.resume {
        checkpoint::load(&options.out, &identity, components.memory.as_mut(), components.learner.as_mut())?
    } else {
        None
    };
    let events = options.out.join("events.jsonl");
    let mut learning =
        Learning::new(config, Some(&events), restored.as_ref().map_or(0, |(state, _)| state.events_bytes))?;
    let (mut stages, mut stage_ends, mut stage_rows) = (Vec::new(), Vec::new(), Vec::new());
    let (mut start, mut seconds_before, mut travel_m) = (0, 0.0, 0.0);
    if let Some((state, annotation)) = restored {
        start = state.position;
        seconds_before = state.seconds;
        travel_m = state.travel_m;
        learning.restore(&state, annotation);
        (stages, stage_ends, stage_rows) = (state.stages, state.stage_ends, state.stage_rows);
    }
    let annotations = match options.annotations_every {
        Some(every) if every > 0 => Some((options.out.join("annotations"), every)),
        _ => None,
    };
    let position = Position { learned: start as u64, last_pose: start.checked_sub(1).map(|i| poses[i]), travel_m };
    let session_options = SessionOptions { events: None, annotations, log: options.log.clone() };
    let mut session = Session::start(config, walk.meta.clone(), components, learning, position, session_options, true)?;
    // A stage is a contiguous run of one scene's train frames: a scene the walk comes
    // back to gets a stage at each visit, so what is forgotten between them is measured.
    let stage_end: Vec<bool> =
        (0..train.len()).map(|i| train.get(i + 1).is_none_or(|next| next.scene != train[i].scene)).collect();
    let continual = config.eval.continual && !test_set.frames.is_empty();
    let holding_out = self_checking(config, test_set);
    let checkpoint_after = |i: usize| options.checkpoint_every.is_some_and(|n| n > 0 && (i + 1).is_multiple_of(n));
    // The frames after which the loop looks at the learner; the last stage's row is the
    // final evaluation, scored after the stream.
    let mut looks = (start..train.len())
        .filter(|&i| i + 1 < train.len() && ((continual && stage_end[i]) || checkpoint_after(i)))
        .peekable();
    session.hold_after(looks.peek().map(|&i| i as u64));
    let bar = progress_bar(train.len(), "stream", options.quiet);
    let started = Instant::now();
    let mut evaluation_seconds = 0.0;
    bar.set_position(start as u64);
    for (i, frame) in train.iter().enumerate().skip(start) {
        let loading = Instant::now();
        let image = walk.load_image(frame)?;
        let truth = walk.load_mask(frame)?;
        session.push(Incoming {
            id: frame.index,
            scene: frame.scene.clone(),
            image,
            truth,
            world_from_base: poses[i],
            stamp_s: frame.timestamp_s,
            // A held-out stretch of the self-check is seen, never learnt from.
            learn: !(holding_out && config.eval.is_held_out(i)),
            load_seconds: loading.elapsed().as_secs_f64(),
        })?;
        if i + 1 == train.len() {
            session.flush()?;
        }
        while let Some(&at) = looks.peek()
            && session.counts().1 > at as u64
        {
            session.wait_learned(at as u64 + 1)?;
            let looking = Instant::now();
            if continual && stage_end[at] {
                let row = session.with_learning(|state| {
                    let (extractor, refiner) = session.predicting();
                    let (memory, learner) = (state.memory.as_ref(), state.learner.as_ref());
                    let calibration = if config.confidence.gate { calibrate(config, memory, learner)? } else { None };
                    let gate = calibration.map(|c| Gate::of(c, config));
                    let decision = decide(config, memory, learner, calibration)?;
                    let predictor = Predictor {
                        extractor,
                        learner,
                        refiner,
                        gate,
                        decision: decision.as_ref(),
                        resolution: config.resolution,
                    };
                    let log_each = |test: &TestFrame, prediction: &ScoreMap| match &options.log {
                        Some(log) => log_test_prediction(log, walk, test, prediction, (at, train[at])),
                        None => Ok(()),
                    };
                    let columns = test_set.score(walk, predictor, log_each)?;
                    Ok::<_, Error>(columns.iter().map(MetricsAccumulator::finish).collect::<Vec<_>>())
                })??;
                stages.push(train[at].scene.clone());
                stage_ends.push(at + 1);
                stage_rows.push(row);
            }
            if checkpoint_after(at) {
                let seconds = seconds_before + started.elapsed().as_secs_f64() - evaluation_seconds;
                let rows = (stages.clone(), stage_ends.clone(), stage_rows.clone());
                session.with_learning(|state| {
                    let saved = state.learning.state(at + 1, rows, seconds)?;
                    checkpoint::save(
                        &options.out,
                        &identity,
                        &saved,
                        state.memory.as_ref(),
                        state.learner.as_ref(),
                        &state.learning.annotation,
                    )
                })??;
            }
            evaluation_seconds += looking.elapsed().as_secs_f64();
            looks.next();
            session.hold_after(looks.peek().map(|&i| i as u64));
        }
        // The annotating and learning threads stay at most a few frames behind.
        session.wait_learned(session.counts().1.saturating_sub(PREPARE_AHEAD))?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let (components, mut learning) = session.finish()?;
    let mut components = components;
    // A ceiling's offline training on what the memory holds (`online.final_steps`,
    // 0 in every method), before the final evaluation.
    if config.online.final_steps > 0 {
        let training = Instant::now();
        learning.train_steps(config.online.final_steps, components.memory.as_mut(), components.learner.as_mut())?;
        learning.stage_seconds.learn += training.elapsed().as_secs_f64();
    }
    // The online loop's own time: the stage evaluations and checkpoints are not part of it.
    let seconds = (seconds_before + started.elapsed().as_secs_f64() - evaluation_seconds).max(0.0);
    let outcome = StreamOutcome {
        annotation: learning.has_annotation_truth.then(|| learning.annotation.finish()),
        annotation_per_scene: learning.annotation_per_scene.clone(),
        report: learning.finish(train.len(), seconds)?,
        stages,
        stage_ends,
        stage_rows,
        last_stage: train.last().map(|f| f.scene.clone()),
    };
    Ok((outcome, components))
}

/// Hands `test`'s `prediction`, made once the train frame `after` (its place in the
/// stream and the frame) was learnt, to `log`.
fn log_test_prediction(
    log: &SharedLog,
    walk: &Walk,
    test: &TestFrame,
    prediction: &ScoreMap,
    (at, after): (usize, &Frame),
) -> Result<()> {
    let image = walk.load_image(test.frame)?;
    let logged = TestPrediction {
        after: at as u64,
        after_stamp_s: after.timestamp_s,
        stage: &after.scene,
        id: test.frame.index,
        scene: &test.frame.scene,
        image: &image,
        truth: &test.truth,
        prediction,
    };
    with_log(log, |log| log.test_prediction(&logged))
}

type Evaluation = (BinaryMetrics, Vec<SceneMetrics>, Option<ConfidenceReport>, Option<ThresholdCeiling>);

/// The final evaluation: overall, per scene, the confidence map's report, each frame at
/// its own best threshold (a ceiling) and the overlays. With a calibration both maps are
/// scored, the plain and the gated one; the run reports the one `confidence.gate` names.
/// A visual log is given each reported map, after `last`, the stream's last train frame.
#[allow(clippy::too_many_arguments)]
fn evaluate(
    config: &PipelineConfig,
    walk: &Walk,
    components: &Components,
    calibration: Option<Calibration>,
    decision: Option<&SceneDecision>,
    test_set: &TestSet,
    options: &RunOptions,
    last: Option<(usize, &Frame)>,
) -> Result<Evaluation> {
    let overlays = options.out.join("overlays");
    if config.eval.overlays_per_scene > 0 && !test_set.frames.is_empty() {
        fs::create_dir_all(&overlays).map_err(|e| Error::io(&overlays, e))?;
    }
    let both = calibration.map(|c| Gate::of(c, config));
    let gating = config.confidence.gate && both.is_some();
    let mut columns = vec![(0usize, MetricsAccumulator::new()); test_set.scenes.len()];
    // Per scene: the counts at each frame's best threshold, the sum of those thresholds
    // and the frames that have one.
    let mut ceilings = vec![(Confusion::default(), 0.0f64, 0usize); test_set.scenes.len()];
    // The map the run does not report (the reported one pools into `overall` below):
    // the plain one when gating, else the gated one, if there is a calibration.
    let mut unreported = MetricsAccumulator::new();
    // Σ confidence and pixel count over test pixels labelled traversable, then not.
    let mut confidence_sums = [(0.0f64, 0u64); 2];
    let bar = progress_bar(test_set.frames.len(), "evaluate", options.quiet);
    for test in &test_set.frames {
        bar.inc(1);
        let maps = test_set.maps(walk, predictor(components, decision, config.resolution), test, both)?;
        let labels = test.truth.labels();
        if let Some((confidence, gated_map)) = &maps.confidence {
            let other = if gating { &maps.traversability } else { gated_map };
            unreported.push(other.values(), labels)?;
            for (label, c) in labels.iter().zip(confidence.values()) {
                let at = match label {
                    Label::Traversable => 0,
                    Label::NotTraversable => 1,
                    Label::Unknown => continue,
                };
                confidence_sums[at].0 += f64::from(*c);
                confidence_sums[at].1 += 1;
            }
        }
        let reported = maps.reported(gating);
        if let (Some(log), Some(last)) = (&options.log, last) {
            log_test_prediction(log, walk, test, reported, last)?;
        }
        let (count, acc) = &mut columns[test.column];
        acc.push(reported.values(), labels)?;
        if let Some((threshold, counts)) = best_image_threshold(reported.values(), labels)? {
            let (ceiling, thresholds, frames) = &mut ceilings[test.column];
            ceiling.merge(&counts);
            *thresholds += threshold.min(1.0);
            *frames += 1;
        }
        if *count < config.eval.overlays_per_scene {
            let name = format!("{}_{:06}.png", sanitise(&test.frame.scene), test.frame.index);
            maps.draw(&overlays.join(name), &walk.load_image(test.frame)?, Some(&test.truth), gating)?;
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
    let overall = overall.finish();
    let threshold_ceiling = (!test_set.frames.is_empty()).then(|| {
        let per_scene: Vec<SceneCeiling> = (test_set.scenes.iter().zip(&ceilings))
            .map(|(scene, (counts, thresholds, frames))| SceneCeiling {
                scene: scene.clone(),
                counts: *counts,
                mean_threshold: (*frames > 0).then(|| thresholds / *frames as f64),
            })
            .collect();
        let mut overall = Confusion::default();
        per_scene.iter().for_each(|s| overall.merge(&s.counts));
        ThresholdCeiling { overall, per_scene }
    });
    let unreported = calibration.is_some().then(|| unreported.finish());
    let (ungated, gated) = match unreported {
        Some(plain) if gating => (plain, Some(overall.clone())),
        gated => (overall.clone(), gated),
    };
    let mean = |(sum, n): (f64, u64)| (n > 0).then(|| sum / n as f64);
    let confidence = (!test_set.frames.is_empty()).then(|| ConfidenceReport {
        k: config.confidence.k,
        start: config.confidence.start,
        gate: config.confidence.gate,
        calibration,
        mean_on_traversable: mean(confidence_sums[0]),
        mean_on_not_traversable: mean(confidence_sums[1]),
        ungated,
        gated,
    });
    Ok((overall, per_scene, confidence, threshold_ceiling))
}

/// Never-seen, non-traversable pixels and how many a map calls traversable, in probes of
/// visited scenes (0) and of unvisited ones (1).
#[derive(Default)]
struct UnknownCounts {
    pixels: [u64; 2],
    called_traversable: [u64; 2],
}

impl UnknownCounts {
    /// Counts the pixels `never_seen` (indices into `scores`).
    fn push(&mut self, never_seen: &[usize], scores: &[f32], unvisited: bool) {
        let at = usize::from(unvisited);
        self.pixels[at] += never_seen.len() as u64;
        self.called_traversable[at] += never_seen.iter().filter(|&&i| scores[i] >= DECISION_THRESHOLD).count() as u64;
    }

    fn shares(&self) -> UnknownShares {
        let share = |called: u64, pixels: u64| (pixels > 0).then(|| called as f64 / pixels as f64);
        UnknownShares {
            all: share(self.called_traversable.iter().sum(), self.pixels.iter().sum()),
            visited_scenes: share(self.called_traversable[0], self.pixels[0]),
            unvisited_scenes: share(self.called_traversable[1], self.pixels[1]),
        }
    }
}

/// The probe frames (issue 18's test of the unknown): what share of the never-seen,
/// non-traversable pixels each map calls traversable, and both maps' metrics on every
/// probe pixel; the first `eval.overlays_per_scene` probes of each scene are drawn.
fn probe(
    config: &PipelineConfig,
    walk: &Walk,
    components: &Components,
    calibration: Option<Calibration>,
    decision: Option<&SceneDecision>,
    options: &RunOptions,
) -> Result<Option<UnknownReport>> {
    let probes = TestSet::probes(walk, options.quiet)?;
    if probes.frames.is_empty() {
        return Ok(None);
    }
    let visited: BTreeSet<&str> = walk.train_frames().map(|f| f.scene.as_str()).collect();
    let both = calibration.map(|c| Gate::of(c, config));
    let gating = config.confidence.gate && both.is_some();
    let overlays = options.out.join("overlays");
    if config.eval.overlays_per_scene > 0 {
        fs::create_dir_all(&overlays).map_err(|e| Error::io(&overlays, e))?;
    }
    let (mut plain, mut gated) = (UnknownCounts::default(), UnknownCounts::default());
    let (mut plain_metrics, mut gated_metrics) = (MetricsAccumulator::new(), MetricsAccumulator::new());
    let mut confidence_sum = (0.0f64, 0u64);
    let mut drawn: BTreeMap<&str, usize> = BTreeMap::new();
    for test in &probes.frames {
        let maps = probes.maps(walk, predictor(components, decision, config.resolution), test, both)?;
        let labels = test.truth.labels();
        let unvisited = !visited.contains(test.frame.scene.as_str());
        // The never-seen, non-traversable pixels (none without a novel mask).
        let never_seen: Vec<usize> = test.novel.as_ref().map_or_else(Vec::new, |novel| {
            (0..labels.len()).filter(|&i| novel.get(i) == Some(&true) && labels[i] == Label::NotTraversable).collect()
        });
        plain_metrics.push(maps.traversability.values(), labels)?;
        plain.push(&never_seen, maps.traversability.values(), unvisited);
        if let Some((confidence, gated_map)) = &maps.confidence {
            gated_metrics.push(gated_map.values(), labels)?;
            gated.push(&never_seen, gated_map.values(), unvisited);
            confidence_sum.0 += never_seen.iter().map(|&i| f64::from(confidence.values()[i])).sum::<f64>();
            confidence_sum.1 += never_seen.len() as u64;
        }
        let count = drawn.entry(test.frame.scene.as_str()).or_default();
        if *count < config.eval.overlays_per_scene {
            let name = format!("probe_{}_{:06}.png", sanitise(&test.frame.scene), test.frame.index);
            maps.draw(&overlays.join(name), &walk.load_image(test.frame)?, Some(&test.truth), gating)?;
        }
        *count += 1;
    }
    Ok(Some(UnknownReport {
        frames: probes.frames.len(),
        pixels_in_visited_scenes: plain.pixels[0],
        pixels_in_unvisited_scenes: plain.pixels[1],
        gate: config.confidence.gate,
        ungated: plain.shares(),
        gated: calibration.is_some().then(|| gated.shares()),
        mean_confidence: (confidence_sum.1 > 0).then(|| confidence_sum.0 / confidence_sum.1 as f64),
        ungated_metrics: plain_metrics.finish(),
        gated_metrics: calibration.is_some().then(|| gated_metrics.finish()),
    }))
}

/// The shortest band a one-class view is cut from, as a share of the frame's height.
const ONE_CLASS_MIN_SHARE: f64 = 0.25;

/// How many rows, counted from the bottom (`from_bottom`) or the top of `truth`, hold
/// nothing but `label`.
fn band_of(truth: &Mask, label: Label, from_bottom: bool) -> usize {
    let (w, h) = (truth.width(), truth.height());
    let row_is = |y: usize| truth.labels()[y * w..(y + 1) * w].iter().all(|l| *l == label);
    if from_bottom {
        (0..h).rev().take_while(|&y| row_is(y)).count()
    } else {
        (0..h).take_while(|&y| row_is(y)).count()
    }
}

/// One-class views (ledger 027): from every test frame, the band at its bottom that holds
/// traversable ground alone and the band at its top that holds nothing traversable, each
/// at least a quarter of the frame high, cut out and predicted as images of their own,
/// as a camera tilted to the ground or facing a wall sees them. A per-image threshold
/// that splits whatever it is shown calls part of such a view the other class.
fn one_class_views(
    config: &PipelineConfig,
    walk: &Walk,
    components: &Components,
    calibration: Option<Calibration>,
    decision: Option<&SceneDecision>,
    test_set: &TestSet,
) -> Result<Option<OneClassReport>> {
    if test_set.frames.is_empty() {
        return Ok(None);
    }
    let gate = calibration.map(|c| Gate::of(c, config));
    let predictor = predictor(components, decision, config.resolution);
    let (mut ground, mut obstacles) = (OneClassCounts::default(), OneClassCounts::default());
    for test in &test_set.frames {
        let (w, h) = (test.truth.width(), test.truth.height());
        let shortest = ((h as f64 * ONE_CLASS_MIN_SHARE).ceil() as usize).max(1);
        let bands = [
            (band_of(&test.truth, Label::Traversable, true), true),
            (band_of(&test.truth, Label::NotTraversable, false), false),
        ];
        // Loaded once, and only for a frame with a band; the walk holds image and mask to
        // its camera's size.
        let mut image = None;
        for (rows, is_ground) in bands.into_iter().filter(|(rows, _)| *rows >= shortest) {
            let image = match &image {
                Some(image) => image,
                None => image.insert(walk.load_image(test.frame)?),
            };
            let top = if is_ground { h - rows } else { 0 };
            let view = image::imageops::crop_imm(image, 0, top as u32, w as u32, rows as u32).to_image();
            let maps = image_maps(predictor, &view, gate)?;
            let values = maps.reported(config.confidence.gate).values();
            let right = values.iter().filter(|&&v| (v >= DECISION_THRESHOLD) == is_ground).count();
            let counts = if is_ground { &mut ground } else { &mut obstacles };
            counts.views += 1;
            counts.pixels += values.len() as u64;
            counts.right += right as u64;
        }
    }
    Ok(Some(OneClassReport { ground: ground.share(), obstacles: obstacles.share() }))
}

/// One kind of one-class view: how many, their pixels, and how many the map calls right.
#[derive(Default)]
struct OneClassCounts {
    views: usize,
    pixels: u64,
    right: u64,
}

impl OneClassCounts {
    fn share(&self) -> OneClassShare {
        OneClassShare {
            views: self.views,
            pixels: self.pixels,
            called_right: (self.pixels > 0).then(|| self.right as f64 / self.pixels as f64),
        }
    }
}

/// The `--look-at` pictures, decoded and brought to the walk's camera size (scaled to
/// cover it, the overhang cropped evenly), with their file stems.
fn load_pictures(paths: &[PathBuf], camera: &imost_core::geometry::PinholeCamera) -> Result<Vec<(String, RgbImage)>> {
    let mut pictures: Vec<(String, RgbImage)> = Vec::new();
    for path in paths {
        let decoded = image::open(path).map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => Error::parse(path, None, None, format!("--look-at: cannot decode the image: {other}")),
        })?;
        let fitted = decoded.resize_to_fill(camera.width, camera.height, image::imageops::FilterType::Triangle);
        let stem = path.file_stem().map_or_else(|| "image".to_owned(), |s| sanitise(&s.to_string_lossy()));
        let mut name = stem.clone();
        let mut k = 1;
        while pictures.iter().any(|(n, _)| *n == name) {
            k += 1;
            name = format!("{stem}-{k}");
        }
        pictures.push((name, fitted.to_rgb8()));
    }
    Ok(pictures)
}

/// The `--look-at` pictures predicted by the trained learner: drawn into `look-at/`
/// (image, the reported traversability, the confidence) and summarised.
fn look_at(
    config: &PipelineConfig,
    pictures: &[(String, RgbImage)],
    components: &Components,
    calibration: Option<Calibration>,
    decision: Option<&SceneDecision>,
    options: &RunOptions,
) -> Result<Vec<LookAtReport>> {
    if pictures.is_empty() {
        return Ok(Vec::new());
    }
    let folder = options.out.join("look-at");
    fs::create_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    let gate = calibration.map(|c| Gate::of(c, config));
    let predictor = predictor(components, decision, config.resolution);
    let mut reports = Vec::new();
    for (name, image) in pictures {
        let maps = image_maps(predictor, image, gate)?;
        maps.draw(&folder.join(format!("{name}.png")), image, None, config.confidence.gate)?;
        let mean = |values: &[f32]| values.iter().map(|v| f64::from(*v)).sum::<f64>() / values.len().max(1) as f64;
        let values = maps.reported(config.confidence.gate).values();
        let confidence = maps.confidence.as_ref().map(|(c, _)| c);
        reports.push(LookAtReport {
            image: name.clone(),
            called_traversable: values.iter().filter(|v| **v >= DECISION_THRESHOLD).count() as f64
                / values.len().max(1) as f64,
            mean_traversability: mean(values),
            mean_confidence: confidence.map(|c| mean(c.values())),
        });
    }
    Ok(reports)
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

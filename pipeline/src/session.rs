//! The online session (paper Fig. 2, live): frames and poses as they come, a prediction
//! for each at once, and supervision delayed as the paper's is.
//!
//! A frame's footprints are the poses the robot reaches after it (eq. 1), so a frame
//! waits until the trajectory has gone `online.d_max_m` past it (or
//! `online.supervision_timeout_s` has passed by the stamps, or
//! `online.max_waiting_frames` frames wait). Then it is annotated (Sec. III-B) on the
//! annotating thread and learnt from (Sec. III-C, III-D) on the learning thread, in
//! order, while the caller's thread goes on observing and predicting: a slow learner
//! step never blocks [`Session::observe`]. The walk runner ([`crate::stream`]) is built
//! on it, and because a frame's look-ahead ends at the first pose past `d_max_m`, the
//! prompts made here are those made from the whole trajectory: the same numbers.

use std::collections::VecDeque;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Instant;

use imost_core::config::{Components, OnlineConfig, PipelineConfig};
use imost_core::footprint::{FootprintParams, FootprintPrompts, look_ahead, project_footprints};
use imost_core::init::{SeededRng, rng_for};
use imost_core::memory::ClusterSummary;
use imost_core::metrics::MetricsAccumulator;
use imost_core::node::{NodeStats, PixelSamples};
use imost_core::walk::WalkMeta;
use imost_core::{
    Annotator, Error, FeatureExtractor, FeatureMap, ImageNode, Label, Learner, Mask, Memory, NamedTensor, Pose,
    Refiner, Result, RgbImage, ScoreMap,
};

use crate::checkpoint::{self, StreamState};
use crate::decision::SceneDecision;
use crate::overlay::write_annotation_overlay;
use crate::predict::{Prediction, StageSeconds as PredictSeconds};
use crate::report::{AnnotationCounts, StageSeconds, StreamReport};
use crate::resolution::Sizes;
use crate::stream::{Gate, Predictor, calibrate, decide, guided_maps, maps_of};
use crate::visual_log::{FrameLoss, LearntFrame, SharedLog, with_log};

/// What a frame is, for its node: its id and scene, its pose and the path length the
/// robot had walked when it was taken.
#[derive(Debug, Clone)]
pub(crate) struct FrameInfo {
    pub(crate) id: u64,
    pub(crate) scene: String,
    pub(crate) world_from_base: Pose,
    pub(crate) travel_m: f64,
    pub(crate) stamp_s: f64,
}

/// One frame given to the session by the walk runner: the image at its input size, its
/// ground truth if it has one, and whether it is learnt from (a held-out stretch of the
/// self-check is seen, never learnt from).
pub(crate) struct Incoming {
    pub(crate) id: u64,
    pub(crate) scene: String,
    pub(crate) image: RgbImage,
    pub(crate) truth: Option<Mask>,
    pub(crate) world_from_base: Pose,
    pub(crate) stamp_s: f64,
    pub(crate) learn: bool,
    /// Seconds spent before the session had it (decoding), counted as extraction.
    pub(crate) load_seconds: f64,
}

/// A frame waiting for the robot to walk on.
struct Waiting {
    world_from_base: Pose,
    stamp_s: f64,
    /// `None` for a frame seen and never learnt from.
    work: Option<Work>,
}

/// What annotating a frame needs.
struct Work {
    info: FrameInfo,
    sizes: Sizes,
    /// The image at the working size.
    image: RgbImage,
    /// Its features, made on the caller's thread: there they overlap the annotation of
    /// the frames before.
    features: FeatureMap,
    truth: Option<Mask>,
    extract_seconds: f64,
}

/// A frame on its way to the annotating thread, with its prompts.
enum Dispatch {
    Annotate(Box<Work>, FootprintPrompts),
    Skip,
}

/// One frame's features and mask, made on the annotating thread; nothing in it
/// depends on the learner.
pub(crate) struct PreparedFrame {
    info: FrameInfo,
    sizes: Sizes,
    /// Features and the annotator's mask, at the working size.
    features: FeatureMap,
    mask: Mask,
    /// The mask at the input's size and the frame's ground truth, when it has one.
    scored: Option<(Mask, Mask)>,
    /// The projected footprints (the prompts' points), at the working size.
    footprints: Vec<(f64, f64)>,
    /// The image at the working size, kept only for a visual log.
    image: Option<RgbImage>,
    extract_seconds: f64,
    annotate_seconds: f64,
}

/// The latest annotation a session made: the frame's sequence number, its mask and the
/// projected footprints it grew from, both at the input's size.
#[derive(Debug, Clone)]
pub struct Annotation {
    pub frame: u64,
    pub mask: Mask,
    /// (x, y) pixels of the footprints ahead of the frame that fell inside its image.
    pub footprints: Vec<(f64, f64)>,
}

/// What the learning thread is given, in order.
enum ToLearn {
    Learn(Box<PreparedFrame>),
    /// A frame with nothing to learn (held out), or one whose annotation failed.
    Skip,
    Failed(Error),
}

/// The learner's side of the online loop: nodes, memory, learner steps and counters.
pub(crate) struct Learning {
    online: OnlineConfig,
    node_rng: SeededRng,
    sample_rng: SeededRng,
    step_rng: SeededRng,
    events: Option<(PathBuf, std::io::BufWriter<fs::File>)>,
    pub(crate) annotation: MetricsAccumulator,
    pub(crate) annotation_per_scene: Vec<AnnotationCounts>,
    pub(crate) has_annotation_truth: bool,
    without_supervision: usize,
    offered: usize,
    steps: usize,
    final_loss: Option<f32>,
    travel_m: f64,
    pub(crate) stage_seconds: StageSeconds,
    /// Frames annotated before the robot had walked `d_max_m` past them.
    supervised_early: usize,
    /// Frames whose supervision was dropped because the learner was behind.
    supervision_dropped: usize,
    /// The losses of the last frame's learner steps.
    frame_losses: Vec<(f32, Vec<(&'static str, f32)>)>,
}

impl Learning {
    /// A fresh learner side. With `events`, the memory's events go to that file, which
    /// keeps its first `events_bytes` (those of the checkpoint it resumes from).
    pub(crate) fn new(config: &PipelineConfig, events: Option<&Path>, events_bytes: u64) -> Result<Self> {
        let events = match events {
            Some(path) => {
                let mut file = fs::OpenOptions::new()
                    .create(true)
                    .write(true)
                    .truncate(false)
                    .open(path)
                    .map_err(|e| Error::io(path, e))?;
                file.set_len(events_bytes).map_err(|e| Error::io(path, e))?;
                std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0)).map_err(|e| Error::io(path, e))?;
                Some((path.to_owned(), std::io::BufWriter::new(file)))
            }
            None => None,
        };
        Ok(Self {
            online: config.online.clone(),
            node_rng: rng_for(config.seed, "node.pixels"),
            sample_rng: rng_for(config.seed, "memory.sample"),
            step_rng: rng_for(config.seed, "learner.step"),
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
            supervised_early: 0,
            supervision_dropped: 0,
            frame_losses: Vec::new(),
        })
    }

    /// One train frame: its image node N(F, M, V) into the memory (Sec. III-C), then K
    /// learner steps on batches the memory samples, with per-node losses fed back.
    fn learn(&mut self, prepared: &PreparedFrame, memory: &mut dyn Memory, learner: &mut dyn Learner) -> Result<()> {
        let started = Instant::now();
        self.frame_losses.clear();
        self.stage_seconds.extract += prepared.extract_seconds;
        self.stage_seconds.annotate += prepared.annotate_seconds;
        let PreparedFrame { info, features, mask, scored, .. } = prepared;
        self.travel_m = info.travel_m;
        if let Some((annotation, truth)) = scored {
            let scores: Vec<f32> =
                annotation.labels().iter().map(|l| f32::from(u8::from(*l == Label::Traversable))).collect();
            self.annotation.push(&scores, truth.labels())?;
            self.has_annotation_truth = true;
            let at = match self.annotation_per_scene.iter().position(|c| c.scene == info.scene) {
                Some(at) => at,
                None => {
                    self.annotation_per_scene
                        .push(AnnotationCounts { scene: info.scene.clone(), ..Default::default() });
                    self.annotation_per_scene.len() - 1
                }
            };
            self.annotation_per_scene[at].add(annotation.labels(), truth.labels());
        }
        if mask.count(Label::Traversable) < self.online.min_traversable_pixels {
            self.without_supervision += 1;
            self.stage_seconds.learn += started.elapsed().as_secs_f64();
            return Ok(());
        }
        let stats = NodeStats::of_traversable(features, mask)?;
        // With a ground context the samples carry the node's own V beside each pixel's
        // features, as a prediction carries its nearest node's (`SceneDecision`).
        let samples = if self.online.ground_context {
            let with_context = features.with_constant_channels(&stats.mean);
            PixelSamples::draw(&with_context, mask, self.online.pixels_per_node, &mut self.node_rng)?
        } else {
            PixelSamples::draw(features, mask, self.online.pixels_per_node, &mut self.node_rng)?
        };
        let node = ImageNode {
            id: info.id,
            scene: info.scene.clone(),
            world_from_base: info.world_from_base,
            travel_m: info.travel_m,
            stats,
            samples,
        };
        self.offered += 1;
        for event in memory.insert(node) {
            if let Some((path, events)) = &mut self.events {
                let line = serde_json::json!({ "frame": info.id, "event": event });
                writeln!(events, "{line}").map_err(|e| Error::io(&*path, e))?;
            }
        }
        self.train_steps(self.online.steps_per_frame, memory, learner)?;
        self.stage_seconds.learn += started.elapsed().as_secs_f64();
        Ok(())
    }

    /// `steps` learner steps on batches the memory samples, with per-node losses fed
    /// back; stops early on an empty memory.
    pub(crate) fn train_steps(
        &mut self,
        steps: usize,
        memory: &mut dyn Memory,
        learner: &mut dyn Learner,
    ) -> Result<()> {
        for _ in 0..steps {
            let report = {
                let batch = memory.sample(self.online.batch_nodes, &mut self.sample_rng);
                if batch.is_empty() {
                    break;
                }
                learner.train_step(&batch, &mut self.step_rng)?
            };
            memory.report_losses(&report.node_losses);
            self.final_loss = Some(report.loss);
            self.frame_losses.push((report.loss, report.terms));
            self.steps += 1;
        }
        Ok(())
    }

    /// The last frame's learner steps, their losses averaged over them.
    fn frame_loss(&self) -> Option<FrameLoss> {
        let (_, names) = self.frame_losses.first()?;
        let steps = self.frame_losses.len();
        let mean = |values: &mut dyn Iterator<Item = f32>| values.sum::<f32>() / steps as f32;
        let total = mean(&mut self.frame_losses.iter().map(|(loss, _)| *loss));
        let terms = names
            .iter()
            .map(|(name, _)| {
                let mut values =
                    self.frame_losses.iter().flat_map(|(_, terms)| terms.iter().filter(|(n, _)| n == name));
                (*name, mean(&mut values.by_ref().map(|(_, v)| *v)))
            })
            .collect();
        Some(FrameLoss { steps, total, terms })
    }

    /// The state a checkpoint saves, after `position` train frames; flushes the events.
    pub(crate) fn state(
        &mut self,
        position: usize,
        (stages, stage_ends, stage_rows): (Vec<String>, Vec<usize>, Vec<Vec<imost_core::metrics::BinaryMetrics>>),
        seconds: f64,
    ) -> Result<StreamState> {
        let events_bytes = match &mut self.events {
            Some((path, events)) => {
                events.flush().map_err(|e| Error::io(&*path, e))?;
                let file = events.get_ref();
                file.sync_all().map_err(|e| Error::io(&*path, e))?;
                file.metadata().map_err(|e| Error::io(&*path, e))?.len()
            }
            None => 0,
        };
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
            last_pose: None,
            supervised_early: self.supervised_early,
            supervision_dropped: self.supervision_dropped,
        })
    }

    /// Takes up a checkpoint's counters, RNG states and annotation pixels.
    pub(crate) fn restore(&mut self, state: &StreamState, annotation: MetricsAccumulator) {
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
        self.supervised_early = state.supervised_early;
        self.supervision_dropped = state.supervision_dropped;
        self.annotation = annotation;
    }

    pub(crate) fn finish(mut self, train_frames: usize, seconds: f64) -> Result<StreamReport> {
        if let Some((path, events)) = &mut self.events {
            events.flush().map_err(|e| Error::io(&*path, e))?;
        }
        Ok(self.report(train_frames, seconds))
    }

    /// The counters as a report, after `train_frames` frames in `seconds`.
    fn report(&self, train_frames: usize, seconds: f64) -> StreamReport {
        StreamReport {
            train_frames,
            frames_without_supervision: self.without_supervision,
            nodes_offered: self.offered,
            learner_steps: self.steps,
            final_loss: self.final_loss,
            seconds,
            frames_per_second: if seconds > 0.0 { train_frames as f64 / seconds } else { 0.0 },
            stage_seconds: self.stage_seconds.clone(),
            supervised_early: self.supervised_early,
            supervision_dropped: self.supervision_dropped,
        }
    }
}

/// The learning thread's state, behind the session's lock.
pub(crate) struct LearnState {
    pub(crate) memory: Box<dyn Memory>,
    pub(crate) learner: Box<dyn Learner>,
    pub(crate) learning: Learning,
    /// Frames (by sequence number) learnt from or skipped.
    learned: u64,
    /// The last sequence number that may be learnt from, while the caller looks.
    hold: Option<u64>,
    failure: Option<String>,
    /// The latest annotation at the working size, with its frame's sizes.
    last_annotation: Option<(Sizes, Annotation)>,
}

/// What the caller's thread predicts with: the learner's weights after a frame, and the
/// confidence calibration and decision threshold of the memory then.
struct Snapshot {
    learned: u64,
    weights: Vec<NamedTensor>,
    gate: Option<Gate>,
    decision: Option<SceneDecision>,
}

struct Shared {
    state: Mutex<Option<LearnState>>,
    changed: Condvar,
    /// Whether the learning thread publishes a [`Snapshot`] after each frame (only once
    /// the session predicts: the walk runner never does).
    publishing: AtomicBool,
    snapshot: Mutex<Option<Arc<Snapshot>>>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Option<LearnState>> {
        self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// What a session writes besides its predictions.
#[derive(Debug, Clone, Default)]
pub struct SessionOptions {
    /// `events.jsonl` of the memory's events, if anywhere.
    pub events: Option<PathBuf>,
    /// Draw every `n`-th train frame's annotation into this folder.
    pub annotations: Option<(PathBuf, usize)>,
    /// Hand every frame learnt from to this visual log ([`crate::visual_log`]).
    pub log: Option<SharedLog>,
}

/// The restored position of a session: the frames already learnt from, the last pose
/// and the path length walked by then.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Position {
    pub(crate) learned: u64,
    pub(crate) last_pose: Option<Pose>,
    pub(crate) travel_m: f64,
}

/// One live session: see the module's documentation.
pub struct Session {
    config: Arc<PipelineConfig>,
    meta: WalkMeta,
    extractor: Arc<dyn FeatureExtractor>,
    annotator: Arc<dyn Annotator>,
    refiner: Option<Arc<dyn Refiner>>,
    /// The learner the caller predicts with, and the snapshot its weights are from.
    viewer: Option<(Box<dyn Learner>, u64)>,
    waiting: VecDeque<Waiting>,
    /// Sequence number of the next frame observed, and of the first one waiting.
    next: u64,
    dispatched: u64,
    last: Option<(Pose, f64)>,
    travel_m: f64,
    /// Walk-runner mode: no frame is ever dropped, the caller waits instead.
    lossless: bool,
    sender: Option<mpsc::Sender<Dispatch>>,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("config", &self.config.name)
            .field("observed", &self.next)
            .field("waiting", &self.waiting.len())
            .finish_non_exhaustive()
    }
}

impl Session {
    /// A live session of `config` for the camera and robot of `meta` (a walk's
    /// `walk.toml`, [`WalkMeta::read`]).
    pub fn new(config: &PipelineConfig, meta: WalkMeta, options: SessionOptions) -> Result<Self> {
        let components = config.build()?;
        let learning = Learning::new(config, options.events.as_deref(), 0)?;
        let position = Position { learned: 0, last_pose: None, travel_m: 0.0 };
        Self::start(config, meta, components, learning, position, options, false)
    }

    /// A session resumed from what [`save`](Self::save) wrote into `dir`. The frames that
    /// were still waiting for their footprints are not kept: the resumed session's
    /// look-ahead starts afresh.
    pub fn resume(config: &PipelineConfig, meta: WalkMeta, dir: &Path, options: SessionOptions) -> Result<Self> {
        let mut components = config.build()?;
        let identity = checkpoint::Identity::live(&config_text(config)?);
        let Some((state, annotation)) =
            checkpoint::load(dir, &identity, components.memory.as_mut(), components.learner.as_mut())?
        else {
            return Err(Error::InvalidInput(format!("{} holds no session checkpoint", dir.display())));
        };
        let mut learning = Learning::new(config, options.events.as_deref(), state.events_bytes)?;
        learning.restore(&state, annotation);
        let last_pose = state.last_pose;
        let position = Position { learned: state.position as u64, last_pose, travel_m: state.travel_m };
        Self::start(config, meta, components, learning, position, options, false)
    }

    /// Starts the annotating and learning threads on `components`, from `position`.
    pub(crate) fn start(
        config: &PipelineConfig,
        meta: WalkMeta,
        components: Components,
        learning: Learning,
        position: Position,
        options: SessionOptions,
        lossless: bool,
    ) -> Result<Self> {
        let Components { extractor, annotator, memory, learner, refiner } = components;
        let config = Arc::new(config.duplicate()?);
        let shared = Arc::new(Shared {
            state: Mutex::new(Some(LearnState {
                memory,
                learner,
                learning,
                learned: position.learned,
                hold: None,
                failure: None,
                last_annotation: None,
            })),
            changed: Condvar::new(),
            publishing: AtomicBool::new(false),
            snapshot: Mutex::new(None),
        });
        if let Some((dir, _)) = &options.annotations {
            fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let (sender, to_annotate) = mpsc::channel::<Dispatch>();
        let (to_learner, to_learn) = mpsc::channel::<ToLearn>();
        let annotating = Annotating {
            shared: Arc::clone(&shared),
            annotator: Arc::clone(&annotator),
            annotations: options.annotations.clone(),
            keep_images: options.log.is_some(),
            next: position.learned,
        };
        let spawn_error = |e| Error::InvalidInput(format!("cannot start a session thread: {e}"));
        // The annotator's parallel scales on a pool of their own, as the learner's steps:
        // in the shared pool they queued behind the caller's extraction of later frames.
        let annotating_pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|_| "imost-annotate-pool".to_owned())
            .build()
            .map_err(|e| Error::InvalidInput(format!("cannot start the annotator's thread: {e}")))?;
        let annotating = std::thread::Builder::new()
            .name("imost-annotate".to_owned())
            .spawn(move || annotating.run(&annotating_pool, &to_annotate, &to_learner))
            .map_err(spawn_error)?;
        let learning = {
            let shared = Arc::clone(&shared);
            let config = Arc::clone(&config);
            let logging =
                options.log.map(|log| Logging { log, extractor: Arc::clone(&extractor), refiner: refiner.clone() });
            // The learner's small matrices gain nothing from threads, and in the shared
            // rayon pool its GEMMs would queue behind the extractor's jobs: it gets a pool
            // of its own.
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .thread_name(|_| "imost-learn-pool".to_owned())
                .build()
                .map_err(|e| Error::InvalidInput(format!("cannot start the learner's thread: {e}")))?;
            std::thread::Builder::new()
                .name("imost-learn".to_owned())
                .spawn(move || learn_in_order(&config, &shared, &pool, &to_learn, position.learned, logging.as_ref()))
                .map_err(spawn_error)?
        };
        Ok(Self {
            config,
            meta,
            extractor,
            annotator,
            refiner,
            viewer: None,
            waiting: VecDeque::new(),
            next: position.learned,
            dispatched: position.learned,
            last: position.last_pose.map(|p| (p, f64::NEG_INFINITY)),
            travel_m: position.travel_m,
            lossless,
            sender: Some(sender),
            shared,
            threads: vec![annotating, learning],
        })
    }

    /// Takes the frame `image` taken at `world_from_base` (the robot's base in the world)
    /// at `stamp_s`, and returns its prediction at `image`'s size, made with what the
    /// learner knows now. The frame waits for the robot to walk on before it is learnt
    /// from. Bad input (another image size, a non-finite or non-rigid pose, a stamp
    /// before the last) is refused and changes nothing.
    pub fn observe(&mut self, image: &RgbImage, world_from_base: Pose, stamp_s: f64) -> Result<Prediction> {
        self.check_frame(image, &world_from_base, stamp_s)?;
        let started = Instant::now();
        let sizes = Sizes::of(&self.config.resolution, image.width(), image.height());
        let working = sizes.image(image).into_owned();
        let features = sizes.features(&*self.extractor, image, &working)?;
        let extract = started.elapsed().as_secs_f64();
        let prediction = self.predict_features(&working, &features, &sizes, extract, started)?;
        let id = self.next;
        let travel_m = self.travel_after(&world_from_base);
        let info = FrameInfo { id, scene: "live".to_owned(), world_from_base, travel_m, stamp_s };
        let work = Work { info, sizes, image: working, features, truth: None, extract_seconds: extract };
        self.enqueue(world_from_base, stamp_s, Some(work))?;
        Ok(prediction)
    }

    /// The prediction for `image` (of any size) with what the learner knows now,
    /// learning nothing from it.
    pub fn predict(&mut self, image: &RgbImage) -> Result<Prediction> {
        self.check_failure()?;
        let started = Instant::now();
        let sizes = Sizes::of(&self.config.resolution, image.width(), image.height());
        let working = sizes.image(image);
        let features = sizes.features(&*self.extractor, image, &working)?;
        let extract = started.elapsed().as_secs_f64();
        self.predict_features(&working, &features, &sizes, extract, started)
    }

    /// A frame from the walk runner: no prediction, nothing ever dropped.
    pub(crate) fn push(&mut self, incoming: Incoming) -> Result<()> {
        self.check_failure()?;
        let Incoming { id, scene, image, truth, world_from_base, stamp_s, learn, load_seconds } = incoming;
        let travel_m = self.travel_after(&world_from_base);
        let work = if learn {
            let started = Instant::now();
            let sizes = Sizes::of(&self.config.resolution, image.width(), image.height());
            let working = sizes.image(&image).into_owned();
            // Made here, not on the annotating thread: the extraction of this frame then
            // runs beside the annotation of the one before (on a 640×480 walk annotated
            // at 320 pixels wide the two had been the loop's whole time per frame).
            let features = sizes.features(&*self.extractor, &image, &working)?;
            Some(Work {
                info: FrameInfo { id, scene, world_from_base, travel_m, stamp_s },
                sizes,
                image: working,
                features,
                truth,
                extract_seconds: load_seconds + started.elapsed().as_secs_f64(),
            })
        } else {
            None
        };
        self.enqueue(world_from_base, stamp_s, work)
    }

    /// Annotates every waiting frame with the footprints known now (the end of a walk).
    pub fn flush(&mut self) -> Result<()> {
        while !self.waiting.is_empty() {
            self.dispatch_oldest(false)?;
        }
        Ok(())
    }

    /// Waits until every frame handed on has been learnt from.
    pub fn settle(&self) -> Result<()> {
        self.wait_learned(self.dispatched)
    }

    /// Frames observed, and of them handed on to be learnt from (or skipped).
    pub fn counts(&self) -> (u64, u64) {
        (self.next, self.dispatched)
    }

    /// Frames learnt from (or skipped) so far.
    pub fn learned(&self) -> u64 {
        self.shared.lock().as_ref().map_or(0, |s| s.learned)
    }

    /// The memory's clusters now.
    pub fn clusters(&self) -> Vec<ClusterSummary> {
        self.shared.lock().as_ref().map_or_else(Vec::new, |s| s.memory.clusters())
    }

    /// The latest annotation, at the input's size (kept once the session predicts).
    pub fn last_annotation(&self) -> Result<Option<Annotation>> {
        let guard = self.shared.lock();
        let Some((sizes, Annotation { frame, mask, footprints })) =
            guard.as_ref().and_then(|s| s.last_annotation.as_ref())
        else {
            return Ok(None);
        };
        let (sx, sy) = (
            f64::from(sizes.input.0) / f64::from(sizes.working.0),
            f64::from(sizes.input.1) / f64::from(sizes.working.1),
        );
        Ok(Some(Annotation {
            frame: *frame,
            mask: sizes.mask_to_input(mask)?,
            footprints: footprints.iter().map(|(x, y)| (x * sx, y * sy)).collect(),
        }))
    }

    /// The counters of the learning side so far.
    pub fn report(&self) -> Result<StreamReport> {
        let guard = self.shared.lock();
        let state = guard.as_ref().ok_or_else(stopped)?;
        Ok(state.learning.report(state.learned as usize, 0.0))
    }

    /// Saves the learnt state into `dir/checkpoint/` (memory, learner with its optimiser,
    /// RNGs, counters), after every frame handed on has been learnt from; the frames
    /// still waiting for their footprints are not saved.
    pub fn save(&self, dir: &Path) -> Result<()> {
        self.settle()?;
        fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let identity = checkpoint::Identity::live(&config_text(&self.config)?);
        self.with_learning(|state| {
            let learned = state.learned as usize;
            let mut saved = state.learning.state(learned, Default::default(), 0.0)?;
            saved.last_pose = self.last.map(|(pose, _)| pose).filter(|_| self.waiting.is_empty());
            saved.travel_m = state.learning.travel_m;
            checkpoint::save(
                dir,
                &identity,
                &saved,
                state.memory.as_ref(),
                state.learner.as_ref(),
                &state.learning.annotation,
            )
        })?
    }

    /// Lets the learning thread learn frames up to sequence number `last` only (`None`:
    /// all), so the caller can look at the learner after exactly that frame.
    pub(crate) fn hold_after(&self, last: Option<u64>) {
        if let Some(state) = self.shared.lock().as_mut() {
            state.hold = last;
        }
        self.shared.changed.notify_all();
    }

    /// Waits until `count` frames have been learnt from (or skipped).
    pub(crate) fn wait_learned(&self, count: u64) -> Result<()> {
        let mut guard = self.shared.lock();
        loop {
            let state = guard.as_mut().ok_or_else(stopped)?;
            if let Some(failure) = &state.failure {
                return Err(Error::InvalidInput(failure.clone()));
            }
            if state.learned >= count {
                return Ok(());
            }
            guard = self.shared.changed.wait(guard).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// Runs `f` on the learning side, with the learning thread paused.
    pub(crate) fn with_learning<T>(&self, f: impl FnOnce(&mut LearnState) -> T) -> Result<T> {
        let mut guard = self.shared.lock();
        Ok(f(guard.as_mut().ok_or_else(stopped)?))
    }

    /// The extractor and refiner the caller's thread predicts with.
    pub(crate) fn predicting(&self) -> (&dyn FeatureExtractor, Option<&dyn Refiner>) {
        (&*self.extractor, self.refiner.as_deref())
    }

    /// Stops the threads once every frame handed on is learnt from, and gives back the
    /// components and the learning side. Frames still waiting are not learnt from: call
    /// [`flush`](Self::flush) first to learn them.
    pub(crate) fn finish(mut self) -> Result<(Components, Learning)> {
        self.settle()?;
        self.sender = None;
        for thread in self.threads.drain(..) {
            thread.join().map_err(|_| Error::InvalidInput("a session thread panicked".to_owned()))?;
        }
        let state = self.shared.lock().take().ok_or_else(stopped)?;
        if let Some(failure) = state.failure {
            return Err(Error::InvalidInput(failure));
        }
        let components = Components {
            extractor: Arc::clone(&self.extractor),
            annotator: Arc::clone(&self.annotator),
            memory: state.memory,
            learner: state.learner,
            refiner: self.refiner.clone(),
        };
        Ok((components, state.learning))
    }

    fn check_failure(&self) -> Result<()> {
        match self.shared.lock().as_ref() {
            Some(LearnState { failure: Some(failure), .. }) => Err(Error::InvalidInput(failure.clone())),
            Some(_) => Ok(()),
            None => Err(stopped()),
        }
    }

    fn check_frame(&self, image: &RgbImage, pose: &Pose, stamp_s: f64) -> Result<()> {
        self.check_failure()?;
        let (width, height) = (self.meta.camera.width, self.meta.camera.height);
        if (image.width(), image.height()) != (width, height) {
            return Err(Error::shape(
                "image",
                format!("{width}×{height} (the camera's)"),
                format!("{}×{}", image.width(), image.height()),
            ));
        }
        let matrix = pose.to_homogeneous();
        if matrix.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidInput("the pose holds a non-finite value".to_owned()));
        }
        if !stamp_s.is_finite() {
            return Err(Error::InvalidInput(format!("the stamp {stamp_s} is not a finite number of seconds")));
        }
        if let Some((_, last)) = self.last
            && stamp_s < last
        {
            return Err(Error::InvalidInput(format!(
                "stamps go backwards: {stamp_s} s after {last} s (a frame's stamp may not be before the last one's)"
            )));
        }
        Ok(())
    }

    /// The path length walked once the robot is at `pose` (the batch loop's sum, in its order).
    fn travel_after(&self, pose: &Pose) -> f64 {
        match &self.last {
            Some((last, _)) => self.travel_m + (pose.translation.vector - last.translation.vector).norm(),
            None => self.travel_m,
        }
    }

    /// Puts a frame in the waiting queue and hands on every frame now ready.
    fn enqueue(&mut self, world_from_base: Pose, stamp_s: f64, work: Option<Work>) -> Result<()> {
        self.travel_m = self.travel_after(&world_from_base);
        self.last = Some((world_from_base, stamp_s));
        self.next += 1;
        self.waiting.push_back(Waiting { world_from_base, stamp_s, work });
        while let Some(oldest_stamp_s) = self.waiting.front().map(|w| w.stamp_s) {
            let poses: Vec<Pose> = self.waiting.iter().map(|w| w.world_from_base).collect();
            let walked_past =
                look_ahead(&poses, &self.meta.base_from_footprint, 0, self.config.online.d_max_m).end < poses.len();
            let timed_out = stamp_s - oldest_stamp_s > self.config.online.supervision_timeout_s;
            if walked_past {
                self.dispatch_oldest(false)?;
            } else if timed_out || self.waiting.len() > self.config.online.max_waiting_frames {
                self.dispatch_oldest(true)?;
            } else {
                break;
            }
        }
        Ok(())
    }

    /// Hands the oldest waiting frame on with the footprints known now; `early` when the
    /// robot has not yet walked `d_max_m` past it.
    fn dispatch_oldest(&mut self, early: bool) -> Result<()> {
        let poses: Vec<Pose> = self.waiting.iter().map(|w| w.world_from_base).collect();
        let Some(oldest) = self.waiting.pop_front() else { return Ok(()) };
        let dispatch = match oldest.work {
            Some(work) => {
                let behind = self.dispatched - self.learned();
                if !self.lossless && behind > self.config.online.max_waiting_frames as u64 {
                    // The learner is that far behind: this frame's supervision is dropped.
                    if let Some(state) = self.shared.lock().as_mut() {
                        state.learning.supervision_dropped += 1;
                    }
                    Dispatch::Skip
                } else {
                    if early && let Some(state) = self.shared.lock().as_mut() {
                        state.learning.supervised_early += 1;
                    }
                    let params = FootprintParams {
                        d_max_m: self.config.online.d_max_m,
                        footprint_width_m: self.meta.footprint_width_m,
                    };
                    let prompts = project_footprints(
                        &work.sizes.annotator_camera(&self.meta.camera),
                        &self.meta.base_from_camera,
                        &self.meta.base_from_footprint,
                        &poses,
                        0,
                        &params,
                    );
                    Dispatch::Annotate(Box::new(work), prompts)
                }
            }
            None => Dispatch::Skip,
        };
        self.dispatched += 1;
        let sender = self.sender.as_ref().ok_or_else(stopped)?;
        sender.send(dispatch).map_err(|_| self.failure_or_stopped())
    }

    fn failure_or_stopped(&self) -> Error {
        match self.check_failure() {
            Err(e) => e,
            Ok(()) => stopped(),
        }
    }

    /// The reported map of one image's features, with the latest snapshot of the learner.
    fn predict_features(
        &mut self,
        working: &RgbImage,
        features: &FeatureMap,
        sizes: &Sizes,
        extract: f64,
        started: Instant,
    ) -> Result<Prediction> {
        let snapshot = self.refresh_viewer()?;
        let (learner, _) = self.viewer.as_ref().ok_or_else(stopped)?;
        let gate = snapshot.as_ref().and_then(|s| s.gate);
        let predictor = Predictor {
            extractor: &*self.extractor,
            learner: learner.as_ref(),
            refiner: self.refiner.as_deref(),
            gate,
            decision: snapshot.as_ref().and_then(|s| s.decision.as_ref()),
            resolution: self.config.resolution,
        };
        let (maps, segment) = guided_maps(predictor, working, features, gate)?;
        let maps = maps.at_input(sizes)?;
        let predict = started.elapsed().as_secs_f64() - extract;
        Ok(Prediction {
            traversability: maps.reported(self.config.confidence.gate).clone(),
            confidence: maps.confidence.map(|(c, _)| c),
            seconds: PredictSeconds { extract, segment, predict },
        })
    }

    /// Brings the caller's learner to the latest snapshot (building it, and asking the
    /// learning thread for snapshots, the first time).
    fn refresh_viewer(&mut self) -> Result<Option<Arc<Snapshot>>> {
        if self.viewer.is_none() {
            let mut learner =
                self.config.build_learner(self.config.resolution.feature_channels(self.extractor.channels()))?;
            // The learner and memory as they are now (a resumed session's, or the initial
            // ones); from here on the learning thread publishes after each frame.
            let config = Arc::clone(&self.config);
            let snapshot = self.with_learning(|state| {
                self.shared.publishing.store(true, Ordering::Release);
                publish(&config, state)
            })??;
            learner.import_weights(&snapshot.weights)?;
            self.viewer = Some((learner, snapshot.learned));
            let mut published = self.shared.snapshot.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            if published.as_ref().is_none_or(|p| p.learned < snapshot.learned) {
                *published = Some(Arc::new(snapshot));
            }
        }
        let snapshot = self.shared.snapshot.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
        if let (Some(snapshot), Some((learner, at))) = (&snapshot, &mut self.viewer)
            && snapshot.learned > *at
        {
            learner.import_weights(&snapshot.weights)?;
            *at = snapshot.learned;
        }
        Ok(snapshot)
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // Hang up and take the learning side away: the threads stop at their next frame.
        self.sender = None;
        drop(self.shared.lock().take());
        self.shared.changed.notify_all();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

fn stopped() -> Error {
    Error::InvalidInput("the session has stopped".to_owned())
}

fn config_text(config: &PipelineConfig) -> Result<String> {
    serde_json::to_string(config).map_err(|e| Error::InvalidInput(format!("cannot encode the config: {e}")))
}

/// The annotating thread: the footprint prompts' mask (Sec. III-B), at the annotator's
/// size and brought back to the working one, and the annotation drawn when asked.
struct Annotating {
    shared: Arc<Shared>,
    annotator: Arc<dyn Annotator>,
    annotations: Option<(PathBuf, usize)>,
    /// Whether the working image goes on to the learning thread (for a visual log).
    keep_images: bool,
    /// Sequence number of the next frame.
    next: u64,
}

impl Annotating {
    fn run(mut self, pool: &rayon::ThreadPool, from: &mpsc::Receiver<Dispatch>, to: &mpsc::Sender<ToLearn>) {
        for dispatch in from {
            let sequence = self.next;
            self.next += 1;
            let message = match dispatch {
                Dispatch::Skip => ToLearn::Skip,
                Dispatch::Annotate(work, prompts) => match pool.install(|| self.prepare(sequence, *work, &prompts)) {
                    Ok(prepared) => ToLearn::Learn(Box::new(prepared)),
                    Err(e) => {
                        // Recorded before this thread lets go of its channel, so a caller
                        // whose next frame finds the channel closed also finds why.
                        if let Some(state) = self.shared.lock().as_mut() {
                            state.failure.get_or_insert_with(|| e.to_string());
                        }
                        self.shared.changed.notify_all();
                        ToLearn::Failed(e)
                    }
                },
            };
            let failed = matches!(message, ToLearn::Failed(_));
            if to.send(message).is_err() || failed {
                return;
            }
        }
    }

    fn prepare(&self, sequence: u64, work: Work, prompts: &FootprintPrompts) -> Result<PreparedFrame> {
        let Work { info, sizes, image, features, truth, extract_seconds } = work;
        let started = Instant::now();
        // The prompts were projected at the annotator's size (`[resolution] annotate_width`).
        let seen = sizes.annotator_image(&image);
        let seen_features = sizes.annotator_features(&features)?;
        let seen_truth = truth.as_ref().map(|t| sizes.mask_to_annotator(t)).transpose()?;
        let seen_mask = self.annotator.annotate_with_truth(&seen, &seen_features, prompts, seen_truth.as_ref())?;
        if let Some((dir, every)) = &self.annotations
            && sequence.is_multiple_of(*every as u64)
        {
            let path = dir.join(format!("{}_{:06}.png", info.scene, info.id));
            write_annotation_overlay(&path, &seen, prompts, &seen_mask, seen_truth.as_ref())?;
        }
        let mask = sizes.mask_from_annotator(seen_mask)?;
        // The annotation is scored at the input's size, as the predictions are.
        let scored = truth.map(|truth| Ok::<_, Error>((sizes.mask_to_input(&mask)?, truth))).transpose()?;
        Ok(PreparedFrame {
            info,
            sizes,
            features,
            mask,
            scored,
            footprints: prompts.points.iter().map(|p| sizes.point_from_annotator((p.x, p.y))).collect(),
            image: self.keep_images.then_some(image),
            extract_seconds,
            annotate_seconds: started.elapsed().as_secs_f64(),
        })
    }
}

/// What the learning thread needs to hand its frames to a visual log.
struct Logging {
    log: SharedLog,
    extractor: Arc<dyn FeatureExtractor>,
    refiner: Option<Arc<dyn Refiner>>,
}

impl Logging {
    /// What the run would report for `prepared` with `state`'s learner and memory now.
    fn predict(&self, config: &PipelineConfig, state: &LearnState, prepared: &PreparedFrame) -> Result<ScoreMap> {
        let (gate, decision) = gate_and_decision(config, state)?;
        let image =
            prepared.image.as_ref().ok_or_else(|| Error::InvalidInput("a logged frame lost its image".into()))?;
        let guide = self.refiner.as_ref().map(|r| r.guide(image, &prepared.features)).transpose()?;
        let predictor = Predictor {
            extractor: &*self.extractor,
            learner: state.learner.as_ref(),
            refiner: self.refiner.as_deref(),
            gate,
            decision: decision.as_ref(),
            resolution: config.resolution,
        };
        let maps = maps_of(predictor, &prepared.features, guide.as_ref(), gate)?;
        Ok(maps.reported(config.confidence.gate).clone())
    }

    /// Hands `prepared`, just learnt from as frame `sequence`, to the log.
    fn log(&self, sequence: u64, prepared: &PreparedFrame, prediction: &ScoreMap, state: &LearnState) -> Result<()> {
        let id = prepared.info.id;
        let image =
            prepared.image.as_ref().ok_or_else(|| Error::InvalidInput("a logged frame lost its image".into()))?;
        let cluster = state.memory.clusters().into_iter().find(|c| c.nodes.contains(&id)).map(|c| c.id);
        let frame = LearntFrame {
            sequence,
            id,
            scene: &prepared.info.scene,
            stamp_s: prepared.info.stamp_s,
            image,
            prediction,
            annotation: &prepared.mask,
            footprints: &prepared.footprints,
            cluster,
            memory_nodes: state.memory.len(),
            loss: state.learning.frame_loss(),
        };
        with_log(&self.log, |log| log.learnt(&frame))
    }
}

/// The learning thread: each frame in order, waiting while the caller holds it back.
fn learn_in_order(
    config: &PipelineConfig,
    shared: &Shared,
    pool: &rayon::ThreadPool,
    from: &mpsc::Receiver<ToLearn>,
    mut sequence: u64,
    logging: Option<&Logging>,
) {
    for message in from {
        let mut guard = shared.lock();
        while guard.as_ref().is_some_and(|s| s.hold.is_some_and(|last| sequence > last)) {
            guard = shared.changed.wait(guard).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        let Some(state) = guard.as_mut() else { return };
        let outcome = match message {
            ToLearn::Skip => Ok(()),
            ToLearn::Failed(e) => Err(e),
            ToLearn::Learn(prepared) => pool.install(|| learn_one(config, state, *prepared, sequence, logging, shared)),
        };
        if let Err(e) = outcome {
            state.failure = Some(e.to_string());
            shared.changed.notify_all();
            return;
        }
        sequence += 1;
        state.learned = sequence;
        if shared.publishing.load(Ordering::Acquire) {
            match publish(config, state) {
                Ok(snapshot) => {
                    *shared.snapshot.lock().unwrap_or_else(std::sync::PoisonError::into_inner) =
                        Some(Arc::new(snapshot));
                }
                Err(e) => {
                    state.failure = Some(e.to_string());
                    shared.changed.notify_all();
                    return;
                }
            }
        }
        shared.changed.notify_all();
    }
}

/// Learns from one frame, keeping its annotation for the caller once the session
/// predicts, and hands it to the log if there is one (predicted before it is learnt from).
fn learn_one(
    config: &PipelineConfig,
    state: &mut LearnState,
    prepared: PreparedFrame,
    sequence: u64,
    logging: Option<&Logging>,
    shared: &Shared,
) -> Result<()> {
    let kept = shared.publishing.load(Ordering::Acquire).then(|| {
        let annotation = Annotation {
            frame: prepared.info.id,
            mask: prepared.mask.clone(),
            footprints: prepared.footprints.clone(),
        };
        (prepared.sizes, annotation)
    });
    let logged = logging.map(|logging| Ok::<_, Error>((logging, logging.predict(config, state, &prepared)?)));
    let logged = logged.transpose()?;
    let LearnState { memory, learner, learning, .. } = state;
    learning.learn(&prepared, memory.as_mut(), learner.as_mut())?;
    if kept.is_some() {
        state.last_annotation = kept;
    }
    if let Some((logging, prediction)) = logged {
        logging.log(sequence, &prepared, &prediction, state)?;
    }
    Ok(())
}

/// The calibration's gate and the decision threshold of `state`'s memory and learner now
/// (none while the memory is empty, but for a ground context of zeros).
fn gate_and_decision(config: &PipelineConfig, state: &LearnState) -> Result<(Option<Gate>, Option<SceneDecision>)> {
    let (memory, learner) = (state.memory.as_ref(), state.learner.as_ref());
    if memory.is_empty() {
        let decision = if config.online.ground_context { decide(config, memory, learner, None)? } else { None };
        return Ok((None, decision));
    }
    let calibration = if config.confidence.gate { calibrate(config, memory, learner)? } else { None };
    let decision = decide(config, memory, learner, calibration)?;
    Ok((calibration.map(|c| Gate::of(c, config)), decision))
}

/// The snapshot the caller predicts with after `state`'s latest frame.
fn publish(config: &PipelineConfig, state: &LearnState) -> Result<Snapshot> {
    let (gate, decision) = gate_and_decision(config, state)?;
    Ok(Snapshot { learned: state.learned, weights: state.learner.export_weights()?, gate, decision })
}

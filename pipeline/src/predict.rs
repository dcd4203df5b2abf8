//! Prediction without learning: a trained run's learner (its `learner.safetensors`) and
//! confidence calibration (`predictor.json` beside it) turn any image into per-pixel
//! traversability at the image's own resolution, the same maps the run's evaluation
//! makes (features → learner → confidence gate → refiner → the image's threshold, at
//! the config's working resolution, then upsampled to the image's), with each stage
//! timed. This is what a robot runs between learner steps.

use std::path::{Path, PathBuf};
use std::time::Instant;

use imost_core::confidence::Calibration;
use imost_core::config::{Components, PipelineConfig};
use imost_core::resolution::ResolutionConfig;
use imost_core::{ConfigError, Error, Result, RgbImage, ScoreMap};

use crate::decision::SceneDecision;
use crate::report::write_json_atomically;
use crate::stream::{Gate, decide, image_maps_timed, predictor};

/// The file beside `learner.safetensors` that keeps what prediction needs besides the
/// weights.
pub const PREDICTOR_FILE: &str = "predictor.json";

/// What a finished run keeps for prediction besides the weights.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PredictorState {
    /// The config's name, to refuse weights of another variant.
    pub config: String,
    /// The confidence map's calibration at the end of the run (`None` when the memory
    /// held no traversable pixel to calibrate on).
    pub calibration: Option<Calibration>,
}

impl PredictorState {
    /// Writes the state into the run folder `out`, beside the weights.
    pub fn write(&self, out: &Path) -> Result<()> {
        write_json_atomically(&out.join(PREDICTOR_FILE), self, "the predictor state")
    }

    fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        serde_json::from_slice(&bytes)
            .map_err(|e| Error::parse(path, None, None, format!("not a predictor state ({PREDICTOR_FILE}): {e}")))
    }
}

/// Seconds each stage of one prediction took.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StageSeconds {
    /// The downscale to the working resolution and the feature extractor.
    pub extract: f64,
    /// The refiner's segmentation of the image (0 without a refiner), made on another
    /// thread beside the learner's pass: within `predict`'s seconds, not after them.
    pub segment: f64,
    /// From the features to the maps at the image's size: the learner's traversability
    /// and reconstruction (and, beside them, the refiner's segmentation), the confidence
    /// gate, the refinement, the image's threshold and the upsampling.
    pub predict: f64,
}

impl StageSeconds {
    /// The prediction's wall time (the segmentation runs within `predict`).
    pub fn total(&self) -> f64 {
        self.extract + self.predict
    }
}

/// One image's prediction, at its own resolution.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// The map the run reports (gated by confidence when the config gates), recentred so
    /// that its image's threshold sits at 0.5.
    pub traversability: ScoreMap,
    /// The confidence map, when the config gates and the run had a calibration.
    pub confidence: Option<ScoreMap>,
    pub seconds: StageSeconds,
}

/// A trained variant ready to predict.
pub struct LivePredictor {
    components: Components,
    /// Whether the config reports the confidence-gated map.
    gating: bool,
    gate: Option<Gate>,
    decision: Option<SceneDecision>,
    resolution: ResolutionConfig,
}

impl std::fmt::Debug for LivePredictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LivePredictor").field("gating", &self.gating).field("gate", &self.gate).finish_non_exhaustive()
    }
}

impl LivePredictor {
    /// The variant `config` with the weights of `weights` (a run's `learner.safetensors`)
    /// and the calibration of the `predictor.json` beside them.
    pub fn load(config: &PipelineConfig, weights: &Path) -> Result<Self> {
        if config.decision.threshold.reads_nodes() {
            return Err(ConfigError::invalid(
                "decision.threshold",
                "a threshold from the memory's nodes needs the memory, which prediction from weights does not \
                 keep; use \"otsu\" or \"fixed\"",
            )
            .into());
        }
        if config.online.ground_context {
            return Err(ConfigError::invalid(
                "online.ground_context",
                "the ground context is read from the memory's nodes, which prediction from weights does not keep",
            )
            .into());
        }
        let mut components = config.build()?;
        components.learner.load(weights)?;
        let state_path: PathBuf = weights.with_file_name(PREDICTOR_FILE);
        let state = PredictorState::read(&state_path)?;
        if state.config != config.name {
            return Err(Error::InvalidInput(format!(
                "{} belongs to the variant `{}`, not `{}`: give the config the weights were trained with",
                state_path.display(),
                state.config,
                config.name
            )));
        }
        let gate = match (config.confidence.gate, state.calibration) {
            (true, Some(calibration)) => Some(Gate::of(calibration, config)),
            _ => None,
        };
        // The fixed and the per-image rules draw nothing from the memory.
        let decision = decide(config, components.memory.as_ref(), components.learner.as_ref(), state.calibration)?;
        Ok(Self { components, gating: config.confidence.gate, gate, decision, resolution: config.resolution })
    }

    /// The prediction for `image`, at its resolution.
    pub fn predict(&self, image: &RgbImage) -> Result<Prediction> {
        let predictor = predictor(&self.components, self.decision.as_ref(), self.resolution);
        let started = Instant::now();
        let (maps, extract, segment) = image_maps_timed(predictor, image, self.gate)?;
        let predict = started.elapsed().as_secs_f64() - extract;
        Ok(Prediction {
            traversability: maps.reported(self.gating).clone(),
            confidence: maps.confidence.map(|(c, _)| c),
            seconds: StageSeconds { extract, segment, predict },
        })
    }
}

//! The configuration registry: one TOML file names each component by `kind`.
//!
//! Each component family has a config trait deserialised by typetag from the `kind`
//! key of its table. A plugin crate implements it under one attribute,
//! [`#[imost_core::plugin(kind, summary)]`](crate::plugin), which gives typetag the kind
//! and registers a [`PluginInfo`] so `imost list` shows it with its summary.

use std::fmt;
use std::path::Path;
use std::sync::Arc;

use crate::annotator::Annotator;
use crate::error::{ConfigError, Error, Result};
use crate::extractor::FeatureExtractor;
use crate::learner::Learner;
use crate::memory::Memory;
use crate::refiner::Refiner;

/// What a component may need to know when it is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BuildContext {
    /// The run's seed, from the top-level `seed` key.
    pub seed: u64,
    /// Channels of the feature maps the extractor produces (0 while building the extractor).
    pub feature_channels: usize,
}

/// Config of a [`FeatureExtractor`]: the `[extractor]` table.
#[typetag::serde(tag = "kind")]
pub trait ExtractorConfig: fmt::Debug + Send + Sync {
    /// Validates the parameters and builds the extractor.
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn FeatureExtractor>, ConfigError>;
}

/// Config of an [`Annotator`]: the `[annotator]` table.
#[typetag::serde(tag = "kind")]
pub trait AnnotatorConfig: fmt::Debug + Send + Sync {
    /// Validates the parameters and builds the annotator.
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Annotator>, ConfigError>;
}

/// Config of a [`Memory`]: the `[memory]` table.
#[typetag::serde(tag = "kind")]
pub trait MemoryConfig: fmt::Debug + Send + Sync {
    /// Validates the parameters and builds the memory.
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Memory>, ConfigError>;
}

/// Config of a [`Learner`]: the `[learner]` table.
#[typetag::serde(tag = "kind")]
pub trait LearnerConfig: fmt::Debug + Send + Sync {
    /// Validates the parameters and builds the learner for `ctx.feature_channels` inputs.
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Learner>, ConfigError>;
}

/// Config of a [`Refiner`]: the optional `[refiner]` table.
#[typetag::serde(tag = "kind")]
pub trait RefinerConfig: fmt::Debug + Send + Sync {
    /// Validates the parameters and builds the refiner.
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Refiner>, ConfigError>;
}

/// The component families, in pipeline order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Family {
    Extractor,
    Annotator,
    Memory,
    Learner,
    Refiner,
}

impl Family {
    /// Every family, in pipeline order.
    pub const ALL: [Family; 5] =
        [Family::Extractor, Family::Annotator, Family::Memory, Family::Learner, Family::Refiner];

    /// The TOML table that configures this family.
    pub fn table(self) -> &'static str {
        match self {
            Family::Extractor => "extractor",
            Family::Annotator => "annotator",
            Family::Memory => "memory",
            Family::Learner => "learner",
            Family::Refiner => "refiner",
        }
    }

    /// The contract the family implements.
    pub fn trait_name(self) -> &'static str {
        match self {
            Family::Extractor => "FeatureExtractor",
            Family::Annotator => "Annotator",
            Family::Memory => "Memory",
            Family::Learner => "Learner",
            Family::Refiner => "Refiner",
        }
    }
}

/// A registered plugin, as `imost list` shows it.
#[derive(Debug)]
pub struct PluginInfo {
    pub family: Family,
    /// The `kind` value that selects it (its typetag name).
    pub kind: &'static str,
    /// One line saying what it is.
    pub summary: &'static str,
}

inventory::collect!(PluginInfo);

/// Every registered plugin, sorted by family then kind.
pub fn plugins() -> Vec<&'static PluginInfo> {
    let mut all: Vec<&PluginInfo> = inventory::iter::<PluginInfo>.into_iter().collect();
    all.sort_by_key(|p| (p.family, p.kind));
    all
}

/// The registered kinds of one family, sorted.
pub fn kinds(family: Family) -> Vec<&'static str> {
    plugins().into_iter().filter(|p| p.family == family).map(|p| p.kind).collect()
}

/// Settings of the online loop (paper Sec. III, Fig. 2).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnlineConfig {
    /// Path length of footprints ahead of an image that supervise it, metres.
    /// Default 3.0, WVN's and the paper's d_max.
    pub d_max_m: f64,
    /// Learner steps after each train frame. Default 1: one step per frame, as WVN's
    /// fixed-rate training does at a ~10 Hz camera.
    pub steps_per_frame: usize,
    /// Nodes drawn from memory per step. Default 8, WVN's batch of images.
    pub batch_nodes: usize,
    /// Labelled pixels a node keeps, stratified half traversable. Default 1024: enough for
    /// a stable per-node loss at 4 KiB·C per node.
    pub pixels_per_node: usize,
    /// Footprint-covered pixels a frame needs to become a node. Default 1.
    pub min_traversable_pixels: usize,
    /// Learner steps after the last train frame, on batches from the memory, before the
    /// final evaluation. Default 0: an online method has no such pass; a ceiling
    /// (`configs/ceilings/oracle-joint.toml`) trains on everything it kept this way.
    pub final_steps: usize,
    /// Seconds (by the frames' stamps) a frame waits for the robot to walk `d_max_m` past
    /// it before it is annotated with the footprints known by then: a robot that stops
    /// still learns. Default 30.
    pub supervision_timeout_s: f64,
    /// Frames that may wait for their footprints at once; the oldest is annotated with
    /// what is known when one more comes. Default 256, a bound on the session's memory
    /// (each waiting frame keeps its features).
    pub max_waiting_frames: usize,
    /// Give the learner the look of the scene's ground beside each pixel's features: a
    /// node's samples carry its own statistics' mean V (the ground it was annotated on),
    /// and an image is predicted with the V of the memory node whose frame looks most like
    /// it (docs/experiments/038). The learner then has twice the extractor's channels.
    /// Default false.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub ground_context: bool,
}

impl Default for OnlineConfig {
    fn default() -> Self {
        Self {
            d_max_m: 3.0,
            steps_per_frame: 1,
            batch_nodes: 8,
            pixels_per_node: 1024,
            min_traversable_pixels: 1,
            final_steps: 0,
            supervision_timeout_s: 30.0,
            max_waiting_frames: 256,
            ground_context: false,
        }
    }
}

impl OnlineConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        crate::error::require_positive("d_max_m", self.d_max_m)?;
        crate::error::require_at_least("batch_nodes", self.batch_nodes, 1)?;
        crate::error::require_at_least("pixels_per_node", self.pixels_per_node, 1)?;
        crate::error::require_at_least("min_traversable_pixels", self.min_traversable_pixels, 1)?;
        crate::error::require_positive("supervision_timeout_s", self.supervision_timeout_s)?;
        crate::error::require_at_least("max_waiting_frames", self.max_waiting_frames, 1)?;
        Ok(())
    }
}

/// Settings of the evaluation on test frames.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Overlay images written per scene (0 for none). Default 2.
    pub overlays_per_scene: usize,
    /// After each stage (a contiguous run of one scene's train frames), also evaluate on
    /// the test frames of every scene: the accuracy matrix R[after stage j][on scene i],
    /// forgetting and backward transfer. Default true.
    pub continual: bool,
    /// On a walk with no labelled test frames (an imported recording), the self-check:
    /// every `holdout_every`-th stretch of `holdout_frames` train frames is held out of
    /// learning, and the learner's prediction on it is checked against the footprints
    /// the robot left there. Default 5; 0 turns it off.
    pub holdout_every: usize,
    /// Train frames per stretch. Default 10.
    pub holdout_frames: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self { overlays_per_scene: 2, continual: true, holdout_every: 5, holdout_frames: 10 }
    }
}

impl EvalConfig {
    /// Whether a walk without labelled test frames gets the self-check.
    pub fn self_check_on(&self) -> bool {
        self.holdout_every > 0 && self.holdout_frames > 0
    }

    /// Whether train frame `i` is held out for the self-check.
    pub fn is_held_out(&self, i: usize) -> bool {
        self.self_check_on() && (i / self.holdout_frames) % self.holdout_every == self.holdout_every - 1
    }
}

/// A whole variant: every component by kind, the seed and the loop settings.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// A name for reports. Default: "unnamed".
    #[serde(default = "default_name")]
    pub name: String,
    /// Seeds every random choice of the run. Default 0.
    #[serde(default)]
    pub seed: u64,
    pub extractor: Box<dyn ExtractorConfig>,
    pub annotator: Box<dyn AnnotatorConfig>,
    pub memory: Box<dyn MemoryConfig>,
    pub learner: Box<dyn LearnerConfig>,
    /// The optional prediction refinement; none leaves the learner's prediction as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refiner: Option<Box<dyn RefinerConfig>>,
    #[serde(default)]
    pub online: OnlineConfig,
    #[serde(default)]
    pub eval: EvalConfig,
    /// The confidence map from the reconstruction error, and whether it gates the prediction.
    #[serde(default)]
    pub confidence: crate::confidence::ConfidenceConfig,
    /// How each image's decision threshold is chosen (default: the paper's fixed 0.5).
    #[serde(default)]
    pub decision: crate::decision::DecisionConfig,
    /// The size the components work at (default: 320 pixels wide at most).
    #[serde(default)]
    pub resolution: crate::resolution::ResolutionConfig,
    /// Where it was read from, for errors found when building (not a key).
    #[serde(skip)]
    pub origin: Option<String>,
}

fn default_name() -> String {
    "unnamed".to_owned()
}

impl PipelineConfig {
    /// Parses a TOML document; `origin` (a path or "embedded default") names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            ConfigError::invalid("", e.to_string().trim_end().to_owned()).from_origin(origin)
        })?;
        let mut config: Self = serde_path_to_error::deserialize(toml::Value::Table(table.clone())).map_err(|e| {
            let key = e.path().to_string();
            let key = if key == "." { String::new() } else { key };
            // typetag buffers a plugin's table, so an error inside it is reported at the
            // table; find the field that holds the offending value.
            let key = refine_key(&table, key, &e.inner().to_string());
            // toml repeats the key on a line of its own; the key is shown already.
            let inner = e.inner().to_string();
            let message = inner.lines().filter(|l| !l.starts_with("in `")).collect::<Vec<_>>().join(" ");
            let message = explain_serde_message(&key, message.trim());
            // Name the misspelt key itself, not only the table holding it.
            let key = match message.strip_prefix("unknown field `").and_then(|r| r.split('`').next()) {
                Some(field) if key.is_empty() => field.to_owned(),
                Some(field) => format!("{key}.{field}"),
                None => key,
            };
            ConfigError::invalid(key, message).from_origin(origin)
        })?;
        config.online.validate().map_err(|e| e.in_table("online").from_origin(origin))?;
        config.confidence.validate().map_err(|e| e.in_table("confidence").from_origin(origin))?;
        config.decision.validate().map_err(|e| e.in_table("decision").from_origin(origin))?;
        config.origin = Some(origin.to_owned());
        Ok(config)
    }

    /// Reads and parses a TOML file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Ok(Self::from_toml(&text, &path.display().to_string())?)
    }

    /// Builds every component, validating its parameters; errors name `table.key`.
    pub fn build(&self) -> Result<Components, ConfigError> {
        self.build_components().map_err(|e| match &self.origin {
            Some(origin) if e.origin.is_none() => e.from_origin(origin.clone()),
            _ => e,
        })
    }

    /// A copy of this config, through its serialised form (the plugin configs are trait
    /// objects): the live session's threads keep one of their own.
    pub fn duplicate(&self) -> Result<Self, ConfigError> {
        let fail = |e: serde_json::Error| ConfigError::invalid("config", format!("cannot copy the config: {e}"));
        let value = serde_json::to_value(self).map_err(fail)?;
        let mut copy: Self = serde_json::from_value(value).map_err(fail)?;
        copy.origin.clone_from(&self.origin);
        Ok(copy)
    }

    /// A second learner of this config for feature maps of `feature_channels` channels,
    /// initialised as [`build`](Self::build)'s is: the live session predicts on it. With
    /// `online.ground_context` it takes twice as many inputs.
    pub fn build_learner(&self, feature_channels: usize) -> Result<Box<dyn Learner>, ConfigError> {
        let inputs = if self.online.ground_context { 2 * feature_channels } else { feature_channels };
        let ctx = BuildContext { seed: self.seed, feature_channels: inputs };
        self.learner.build(&ctx).map_err(|e| e.in_table("learner"))
    }

    fn build_components(&self) -> Result<Components, ConfigError> {
        let mut ctx = BuildContext { seed: self.seed, feature_channels: 0 };
        let extractor = self.extractor.build(&ctx).map_err(|e| e.in_table("extractor"))?;
        ctx.feature_channels = self.resolution.feature_channels(extractor.channels());
        Ok(Components {
            annotator: Arc::from(self.annotator.build(&ctx).map_err(|e| e.in_table("annotator"))?),
            memory: self.memory.build(&ctx).map_err(|e| e.in_table("memory"))?,
            learner: self.build_learner(ctx.feature_channels)?,
            refiner: match &self.refiner {
                Some(refiner) => Some(Arc::from(refiner.build(&ctx).map_err(|e| e.in_table("refiner"))?)),
                None => None,
            },
            extractor: Arc::from(extractor),
        })
    }
}

/// For an "unknown variant `x`" reported at a plugin table, the key of the field (other
/// than `kind`) whose value is `x`, if there is one; else `key` unchanged.
fn refine_key(table: &toml::Table, key: String, message: &str) -> String {
    let Some(found) = message.strip_prefix("unknown variant `").and_then(|m| m.split('`').next()) else {
        return key;
    };
    let Some(toml::Value::Table(plugin)) = table.get(&key) else { return key };
    if plugin.get("kind").and_then(toml::Value::as_str) == Some(found) {
        return key;
    }
    plugin
        .iter()
        .find(|(field, value)| field.as_str() != "kind" && value.as_str() == Some(found))
        .map_or(key.clone(), |(field, _)| format!("{key}.{field}"))
}

/// Turns typetag's "unknown variant" message into one that says it is about `kind` and
/// lists the registered kinds of that family.
fn explain_serde_message(key: &str, message: &str) -> String {
    let family = Family::ALL.into_iter().find(|f| key == f.table() || key.strip_suffix(".kind") == Some(f.table()));
    match family {
        Some(family) if message.starts_with("unknown variant") => {
            let found = message.split('`').nth(1).unwrap_or("?");
            format!("unknown {} kind `{found}`; registered kinds: {}", family.table(), kinds(family).join(", "))
        }
        Some(family) if message.contains("missing field `kind`") => {
            format!("missing `kind`; registered kinds: {}", kinds(family).join(", "))
        }
        _ => message.to_owned(),
    }
}

/// The built components of a pipeline.
///
/// The three that never learn are shared (`Arc`): the live session's threads hold them
/// beside the caller.
pub struct Components {
    pub extractor: Arc<dyn FeatureExtractor>,
    pub annotator: Arc<dyn Annotator>,
    pub memory: Box<dyn Memory>,
    pub learner: Box<dyn Learner>,
    pub refiner: Option<Arc<dyn Refiner>>,
}

impl fmt::Debug for Components {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Components")
            .field("extractor_channels", &self.extractor.channels())
            .field("memory_nodes", &self.memory.len())
            .finish_non_exhaustive()
    }
}

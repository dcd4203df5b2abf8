//! Each image's decision threshold, chosen from what the run itself has (issue 29; the
//! rules and the recentring are in [`imost_core::decision`]).
//!
//! `nearest_nodes` scores the labelled pixels of memory nodes with the learner as it is
//! now, once per evaluation; an image then takes the threshold that best separates the
//! pixels of the nodes whose scene statistics V are nearest its own, by the divergence
//! IDM clusters with (paper eq. 2). The image's V is taken, like a node's, over the pixels
//! it calls traversable at 0.5 (its highest-scoring twentieth when it calls none).
//! `levels_by_share` reads the same nearest nodes for the share of their frames their
//! masks called traversable, and takes the one of the image's own splits that calls that
//! share of the image traversable.

use imost_core::confidence::{Calibration, Ramp};

use crate::context::GroundContext;
use imost_core::decision::{
    DecisionConfig, ThresholdRule, best_split, mean_of, nearest_share, recentre, split_candidates,
};
use imost_core::metrics::DECISION_THRESHOLD;
use imost_core::{FeatureMap, ImageNode, Label, Learner, Mask, Memory, NodeStats, Result, ScoreMap};
use imost_memories::divergence::{Gaussian, Reduction, symmetric_kl};
use rand::RngCore;

/// σ floor of the scene statistics, IDM's default.
const SIGMA_FLOOR: f64 = 1e-3;

/// The share of an image's pixels, highest scores first, that stands for its ground when
/// it calls no pixel traversable.
const FALLBACK_SHARE: f64 = 0.05;

/// A rule other than `fixed`, ready to choose each image's threshold.
#[derive(Debug)]
pub struct SceneDecision {
    config: DecisionConfig,
    /// Whether the gated map is the reported one (its pixels give an image's V).
    gating: bool,
    references: Vec<Reference>,
    /// The ground context each image is predicted with (`online.ground_context`).
    context: Option<GroundContext>,
}

/// One memory node as `nearest_nodes` reads it.
#[derive(Debug)]
struct Reference {
    scene: Gaussian,
    /// (score, traversable) of the node's labelled pixels, in the plain map (empty for a
    /// rule that reads no scores).
    plain: Vec<(f32, bool)>,
    /// The same in the gated map, when there is a gate.
    gated: Option<Vec<(f32, bool)>>,
    /// How many pixels of the node's frame its mask called traversable, at the working
    /// size every frame of a walk shares.
    traversable_pixels: usize,
}

impl SceneDecision {
    /// The decision for `config` on the memory and learner as they are now, with the
    /// ground context drawn from the memory when `ground_context`; `None` for the fixed
    /// 0.5 without a context. `gate` is the confidence calibration the maps are gated with.
    pub fn calibrate(
        config: &DecisionConfig,
        memory: &dyn Memory,
        learner: &dyn Learner,
        gate: Option<(Calibration, Ramp)>,
        gating: bool,
        ground_context: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<Self>> {
        let references = match config.threshold {
            ThresholdRule::Fixed if !ground_context => return Ok(None),
            ThresholdRule::Fixed | ThresholdRule::Otsu => Vec::new(),
            // `levels_by_share` reads the nodes' V and masks, not their pixels' scores.
            ThresholdRule::LevelsByShare => references(config, memory, None, rng)?,
            ThresholdRule::NearestNodes | ThresholdRule::OtsuAndNodes => {
                references(config, memory, Some((learner, gate)), rng)?
            }
        };
        let context = ground_context.then(|| GroundContext::of(distinct_nodes(memory, config.calibration_nodes, rng)));
        Ok(Some(Self { config: config.clone(), gating, references, context }))
    }

    /// The ground context images are predicted with, if the variant has one.
    pub fn context(&self) -> Option<&GroundContext> {
        self.context.as_ref()
    }

    /// Whether the threshold is chosen and applied before the refiner.
    pub fn before_refiner(&self) -> bool {
        self.config.before_refiner
    }

    /// The plain and (if any) gated maps of one image, each recentred on its threshold.
    pub fn decide(
        &self,
        features: &FeatureMap,
        plain: ScoreMap,
        gated: Option<ScoreMap>,
    ) -> Result<(ScoreMap, Option<ScoreMap>)> {
        let otsu = |values: &[f32]| self.config.otsu(values);
        let thresholds = match self.config.threshold {
            ThresholdRule::Fixed => return Ok((plain, gated)),
            ThresholdRule::Otsu => (otsu(plain.values()), gated.as_ref().and_then(|g| otsu(g.values()))),
            ThresholdRule::NearestNodes => node_thresholds(&self.nearest(features, &plain, gated.as_ref())?),
            ThresholdRule::OtsuAndNodes => {
                let (plain_nodes, gated_nodes) = node_thresholds(&self.nearest(features, &plain, gated.as_ref())?);
                let gated_otsu = gated.as_ref().and_then(|g| otsu(g.values()));
                (mean_of(&[otsu(plain.values()), plain_nodes]), mean_of(&[gated_otsu, gated_nodes]))
            }
            ThresholdRule::LevelsByShare => {
                let nearest = self.nearest(features, &plain, gated.as_ref())?;
                share_thresholds(&nearest, features.pixel_count(), &plain, gated.as_ref())
            }
        };
        let apply = |map: ScoreMap, threshold: Option<f32>| match threshold {
            Some(t) => recentre(&map, self.config.bounded(t)),
            None => Ok(map),
        };
        let gated = match gated {
            Some(map) => Some(apply(map, thresholds.1)?),
            None => None,
        };
        Ok((apply(plain, thresholds.0)?, gated))
    }

    /// The `neighbours` references nearest the scene of an image with `features` and the
    /// `plain` and `gated` maps (V is read from the reported one).
    fn nearest(&self, features: &FeatureMap, plain: &ScoreMap, gated: Option<&ScoreMap>) -> Result<Vec<&Reference>> {
        let reported = if self.gating { gated.unwrap_or(plain) } else { plain };
        let values = reported.values();
        let cut = if values.iter().any(|&v| v >= DECISION_THRESHOLD) || values.is_empty() {
            DECISION_THRESHOLD
        } else {
            // The lowest score of the highest-scoring share: a selection, not a sort.
            let top = ((values.len() as f64 * FALLBACK_SHARE).ceil() as usize).clamp(1, values.len());
            let mut scores = values.to_vec();
            *scores.select_nth_unstable_by(top - 1, |a, b| b.total_cmp(a)).1
        };
        let labels =
            values.iter().map(|&v| if v >= cut { Label::Traversable } else { Label::NotTraversable }).collect();
        let mask = Mask::new(reported.width(), reported.height(), labels)?;
        let scene = Gaussian::of(&NodeStats::of_traversable(features, &mask)?, SIGMA_FLOOR);
        let mut by_distance: Vec<(f64, &Reference)> =
            self.references.iter().map(|r| (symmetric_kl(&scene, &r.scene, Reduction::Mean), r)).collect();
        by_distance.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(by_distance.into_iter().take(self.config.neighbours).map(|(_, r)| r).collect())
    }
}

/// The thresholds of the plain and gated maps that best split the labelled pixels of
/// the `nearest` nodes.
fn node_thresholds(nearest: &[&Reference]) -> (Option<f32>, Option<f32>) {
    let mut plain_pairs: Vec<(f32, bool)> = nearest.iter().flat_map(|r| r.plain.iter().copied()).collect();
    let mut gated_pairs: Vec<(f32, bool)> =
        nearest.iter().filter_map(|r| r.gated.as_ref()).flatten().copied().collect();
    (best_split(&mut plain_pairs), best_split(&mut gated_pairs))
}

/// The thresholds of the plain and gated maps (of `pixels` pixels) among each map's own
/// splits that call the share of the image traversable nearest the `nearest` nodes'
/// masks' share.
fn share_thresholds(
    nearest: &[&Reference],
    pixels: usize,
    plain: &ScoreMap,
    gated: Option<&ScoreMap>,
) -> (Option<f32>, Option<f32>) {
    if nearest.is_empty() {
        return (None, None);
    }
    let pixels = pixels.max(1) as f64;
    let share =
        nearest.iter().map(|r| (r.traversable_pixels as f64 / pixels).min(1.0)).sum::<f64>() / nearest.len() as f64;
    let choose = |map: &ScoreMap| nearest_share(map.values(), &split_candidates(map.values()), share);
    (choose(plain), gated.and_then(choose))
}

/// The distinct nodes of `draws` draws from `memory` (its own sampling), in id order.
pub(crate) fn distinct_nodes<'m>(memory: &'m dyn Memory, draws: usize, rng: &mut dyn RngCore) -> Vec<&'m ImageNode> {
    let mut drawn = memory.sample(draws, rng);
    drawn.sort_by_key(|node| node.id);
    drawn.dedup_by_key(|node| node.id);
    drawn
}

/// The learner that scores a reference's labelled pixels, and the gate of the gated map.
type Scoring<'a> = (&'a dyn Learner, Option<(Calibration, Ramp)>);

/// The distinct nodes of `calibration_nodes` draws; with `scoring`'s learner (and gate),
/// each with its labelled pixels scored.
fn references(
    config: &DecisionConfig,
    memory: &dyn Memory,
    scoring: Option<Scoring>,
    rng: &mut dyn RngCore,
) -> Result<Vec<Reference>> {
    let drawn = distinct_nodes(memory, config.calibration_nodes, rng);
    let mut references = Vec::with_capacity(drawn.len());
    for node in drawn.into_iter().filter(|n| n.stats.pixel_count > 0) {
        let samples = &node.samples;
        let channels = samples.channels();
        let kept: Vec<(usize, bool)> = samples
            .labels()
            .iter()
            .enumerate()
            .filter(|(_, l)| **l != Label::Unknown)
            .map(|(i, l)| (i, *l == Label::Traversable))
            .collect();
        if kept.is_empty() {
            continue;
        }
        let (plain, gated) = match scoring {
            None => (Vec::new(), None),
            Some((learner, gate)) => {
                let rows = kept.iter().map(|&(i, _)| &samples.features()[i * channels..(i + 1) * channels]);
                let map = FeatureMap::from_pixel_rows(channels, rows)?;
                let scores = learner.predict(&map)?;
                let pairs = |values: &[f32]| values.iter().zip(&kept).map(|(&s, &(_, t))| (s, t)).collect::<Vec<_>>();
                let gated = match gate {
                    Some((calibration, ramp)) => {
                        let confidence = calibration.confidence_map(&learner.reconstruction_error(&map)?, ramp)?;
                        let values: Vec<f32> =
                            scores.values().iter().zip(confidence.values()).map(|(p, c)| p * c).collect();
                        Some(pairs(&values))
                    }
                    None => None,
                };
                (pairs(scores.values()), gated)
            }
        };
        references.push(Reference {
            scene: Gaussian::of(&node.stats, SIGMA_FLOOR),
            plain,
            gated,
            traversable_pixels: node.stats.pixel_count,
        });
    }
    Ok(references)
}

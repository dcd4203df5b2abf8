//! Training batches of pixels drawn from memory nodes, and chunked whole-image inference,
//! shared by every backend so they see the same rows in the same order.

use imost_core::{Error, FeatureMap, ImageNode, Label, NodeId};
use rand::RngCore;

/// Pixel rows drawn from a batch of nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct PixelBatch {
    /// Row-major features, `labels.len()` × d.
    pub features: Vec<f32>,
    pub labels: Vec<Label>,
    /// Which node of the batch each row came from.
    pub owner: Vec<usize>,
}

impl PixelBatch {
    /// Up to `per_node` rows from each node, drawn without replacement by `rng`; refuses
    /// an empty batch, nodes of the wrong width and non-finite features.
    pub fn draw(batch: &[&ImageNode], d: usize, per_node: usize, rng: &mut dyn RngCore) -> imost_core::Result<Self> {
        if batch.is_empty() {
            return Err(Error::InvalidInput("training batch is empty".into()));
        }
        let mut out = Self { features: Vec::new(), labels: Vec::new(), owner: Vec::new() };
        for (slot, node) in batch.iter().enumerate() {
            let samples = &node.samples;
            if samples.channels() != d {
                return Err(Error::shape(
                    format!("node {}", node.id),
                    format!("{d} channels"),
                    format!("{} channels", samples.channels()),
                ));
            }
            for row in rand::seq::index::sample(rng, samples.len(), per_node.min(samples.len())) {
                let features = &samples.features()[row * d..(row + 1) * d];
                if let Some(bad) = features.iter().find(|v| !v.is_finite()) {
                    return Err(Error::InvalidInput(format!("node {} holds a non-finite feature {bad}", node.id)));
                }
                out.features.extend_from_slice(features);
                out.labels.push(samples.labels()[row]);
                out.owner.push(slot);
            }
        }
        if out.labels.is_empty() {
            return Err(Error::InvalidInput("training batch holds no pixels".into()));
        }
        Ok(out)
    }

    pub fn rows(&self) -> usize {
        self.labels.len()
    }

    /// 1.0 where `keep(label)`, else 0.0, one per row.
    pub fn indicator(&self, keep: impl Fn(Label) -> bool) -> Vec<f32> {
        self.labels.iter().map(|&l| f32::from(u8::from(keep(l)))).collect()
    }

    /// Rows labelled traversable.
    pub fn positives(&self) -> usize {
        self.labels.iter().filter(|&&l| l == Label::Traversable).count()
    }

    /// Mean of `per_row` over each node's traversable rows: the per-node reconstruction
    /// loss the memory samples by. Nodes without a traversable row are left out.
    pub fn node_losses(&self, batch: &[&ImageNode], per_row: &[f32]) -> Vec<(NodeId, f32)> {
        let mut sums = vec![(0.0f64, 0usize); batch.len()];
        for ((&value, &slot), &label) in per_row.iter().zip(&self.owner).zip(&self.labels) {
            if label == Label::Traversable {
                sums[slot].0 += f64::from(value);
                sums[slot].1 += 1;
            }
        }
        batch
            .iter()
            .zip(sums)
            .filter(|(_, (_, count))| *count > 0)
            .map(|(node, (sum, count))| (node.id, (sum / count as f64) as f32))
            .collect()
    }
}

/// Refuses a map of another width than the learner's `d` channels, or with a non-finite
/// feature, before inference.
pub fn check_map(features: &FeatureMap, d: usize) -> imost_core::Result<()> {
    if features.channels() != d {
        return Err(Error::shape("feature map", format!("{d} channels"), format!("{} channels", features.channels())));
    }
    features.check_finite()
}

/// Rows per forward pass at inference, to bound memory on large images.
pub const INFERENCE_CHUNK: usize = 16_384;

/// Runs `pass(rows, n)` over every pixel of `features` (pixel-major, n rows × d per
/// call) and concatenates its two per-row outputs (traversability, reconstruction
/// error); refuses maps of the wrong width and non-finite features first.
pub fn infer_chunked(
    features: &FeatureMap,
    d: usize,
    mut pass: impl FnMut(&[f32], usize) -> imost_core::Result<(Vec<f32>, Vec<f32>)>,
) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
    check_map(features, d)?;
    let rows = features.to_pixel_major();
    let n = features.pixel_count();
    let (mut trav, mut reco) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for start in (0..n).step_by(INFERENCE_CHUNK) {
        let end = (start + INFERENCE_CHUNK).min(n);
        let (t, r) = pass(&rows[start * d..end * d], end - start)?;
        if t.len() != end - start || r.len() != end - start {
            return Err(Error::Backend {
                backend: "learner",
                message: format!("inference returned {} / {} values for {} rows", t.len(), r.len(), end - start),
            });
        }
        trav.extend(t);
        reco.extend(r);
    }
    Ok((trav, reco))
}

/// Refuses a non-finite training loss before the backend applies the update.
pub fn check_loss(loss: f32) -> imost_core::Result<f32> {
    if loss.is_finite() {
        Ok(loss)
    } else {
        Err(Error::InvalidInput(format!("training loss is {loss}; refusing the update")))
    }
}

//! `fastsam`: the paper's SSA annotator (Sec. III-B) on FastSAM itself. A user-supplied
//! YOLOv8-seg model (FastSAM-s or FastSAM-x exported to ONNX) proposes every mask in
//! the image ("everything" mode); FastSAM's point prompt ([`crate::prompt`]) then picks
//! the ones under the projected footprints.
//!
//! The decode follows FastSAM's and Ultralytics' public code (REFERENCE.md):
//! letterbox to a square input (grey 114 padding, bilinear resize), detections as
//! `[cx, cy, w, h, class scores…, 32 mask coefficients]` columns, confidence filter and
//! greedy NMS, FastSAM's full-image box rule, then full-resolution ("retina") masks:
//! coefficients · prototypes, padding cropped, bilinear upsampling to the image,
//! cropped to the box, logits > 0 (sigmoid > 0.5).
//!
//! The model runs on any [`Runtime`] this build links (ort by default).

use std::path::PathBuf;

use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::model::{ModelRunner, Runtime, Tensor, describe, open_model_for_config};
use imost_core::{Annotator, ConfigError, Error, FeatureMap, FootprintPrompts, Label, Mask, Result, RgbImage};

use imost_imaging::resize::axis;

use crate::prompt::{Candidates, Outside, has_positive, prompt_points, select};

/// Mask coefficients per detection (YOLOv8-seg's prototype count).
pub const MASK_COEFFICIENTS: usize = 32;
/// The prototype map's stride relative to the network input.
pub const PROTOTYPE_STRIDE: usize = 4;
/// Letterbox padding value (Ultralytics).
const PAD_VALUE: f32 = 114.0 / 255.0;
/// FastSAM snaps box edges this close (input pixels) to the border onto it.
const BORDER_SNAP: f32 = 20.0;
/// A box overlapping the whole input above this IoU becomes the whole input (FastSAM).
const FULL_IMAGE_IOU: f32 = 0.9;

/// `kind = "fastsam"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FastSamConfig {
    /// The exported model (ONNX for `runtime = "ort"`); relative to the working directory.
    pub model: PathBuf,
    /// Which runtime runs the model. Default `ort`.
    #[serde(default = "default_runtime")]
    pub runtime: Runtime,
    /// The square network input, pixels. Default 1024 (FastSAM's recommended call).
    #[serde(default = "default_image_size")]
    pub image_size: usize,
    /// Detections scoring at or below this are dropped. Default 0.4.
    #[serde(default = "default_confidence")]
    pub confidence: f32,
    /// NMS drops a box overlapping a better one above this IoU. Default 0.9.
    #[serde(default = "default_iou")]
    pub iou: f32,
    /// At most this many masks per image after NMS. Default 300 (Ultralytics).
    #[serde(default = "default_max_detections")]
    pub max_detections: usize,
    /// Negative prompts on a grid over this top fraction of the image; 0 (default) is off.
    #[serde(default)]
    pub negative_top_fraction: f64,
    /// Extra positive prompts from the footprint swath; 0 (default) prompts with the foot
    /// centres only, as the paper does.
    #[serde(default)]
    pub swath_prompts: usize,
    /// Pixels outside the prompted union. Default `not_traversable`.
    #[serde(default = "default_outside")]
    pub outside: Outside,
}

fn default_runtime() -> Runtime {
    Runtime::Ort
}
fn default_image_size() -> usize {
    1024
}
fn default_confidence() -> f32 {
    0.4
}
fn default_iou() -> f32 {
    0.9
}
fn default_max_detections() -> usize {
    300
}
fn default_outside() -> Outside {
    Outside::NotTraversable
}

impl FastSamConfig {
    /// The defaults around `model`.
    pub fn with_model(model: impl Into<PathBuf>) -> Self {
        Self {
            model: model.into(),
            runtime: default_runtime(),
            image_size: default_image_size(),
            confidence: default_confidence(),
            iou: default_iou(),
            max_detections: default_max_detections(),
            negative_top_fraction: 0.0,
            swath_prompts: 0,
            outside: default_outside(),
        }
    }

    fn validate(&self) -> std::result::Result<(), ConfigError> {
        if self.image_size == 0 || !self.image_size.is_multiple_of(32) {
            return Err(ConfigError::invalid(
                "image_size",
                format!("must be a positive multiple of 32 (the network stride), found {}", self.image_size),
            ));
        }
        for (key, value) in [("confidence", self.confidence), ("iou", self.iou)] {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                return Err(ConfigError::invalid(key, format!("must be in [0, 1], found {value}")));
            }
        }
        imost_core::error::require_at_least("max_detections", self.max_detections, 1)?;
        if !(self.negative_top_fraction.is_finite() && (0.0..=1.0).contains(&self.negative_top_fraction)) {
            return Err(ConfigError::invalid(
                "negative_top_fraction",
                format!("must be in [0, 1], found {}", self.negative_top_fraction),
            ));
        }
        Ok(())
    }
}

#[imost_core::plugin(
    "fastsam",
    "FastSAM (a YOLOv8-seg ONNX model you supply) + FastSAM's point prompt: the paper's SSA module"
)]
impl AnnotatorConfig for FastSamConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Annotator>, ConfigError> {
        self.validate()?;
        let runner = open_model_for_config(self.runtime, &self.model)?;
        Ok(Box::new(FastSam::new(self.clone(), runner).map_err(|e| ConfigError::invalid("model", e.to_string()))?))
    }
}

/// Where the image sits inside the letterboxed input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Input pixels per image pixel.
    pub gain: f32,
    /// Left and top padding, input pixels.
    pub pad: (usize, usize),
    /// The resized image inside the input.
    pub resized: (usize, usize),
}

impl Letterbox {
    /// Ultralytics' `LetterBox` (centred, no stride rounding) of a `width`×`height` image.
    pub fn new(width: usize, height: usize, size: usize) -> Self {
        let gain = (size as f32 / height as f32).min(size as f32 / width as f32);
        let resized = ((width as f32 * gain).round() as usize, (height as f32 * gain).round() as usize);
        let half = |free: usize| (free as f32 / 2.0 - 0.1).round().max(0.0) as usize;
        Self { gain, pad: (half(size - resized.0), half(size - resized.1)), resized }
    }
}

/// The network input for `image`: RGB in [0, 1], CHW, letterboxed to `size`×`size`.
pub fn letterbox(image: &RgbImage, size: usize) -> (Tensor, Letterbox) {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let placement = Letterbox::new(w, h, size);
    let (rw, rh) = placement.resized;
    let mut data = vec![PAD_VALUE; 3 * size * size];
    let raw = image.as_raw();
    // Bilinear with half-pixel centres (OpenCV's INTER_LINEAR).
    let (xs, ys) = (axis(rw, w), axis(rh, h));
    for (oy, &(y0, y1, fy)) in ys.iter().enumerate() {
        for (ox, &(x0, x1, fx)) in xs.iter().enumerate() {
            let at = |x: usize, y: usize, c: usize| raw[(y * w + x) * 3 + c] as f32;
            let out = (oy + placement.pad.1) * size + ox + placement.pad.0;
            for c in 0..3 {
                let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
                let bottom = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
                data[c * size * size + out] = (top * (1.0 - fy) + bottom * fy) / 255.0;
            }
        }
    }
    (Tensor { shape: vec![1, 3, size, size], data }, placement)
}

/// One kept detection, in input pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// `[x1, y1, x2, y2]`.
    pub bbox: [f32; 4],
    pub score: f32,
    pub coefficients: Vec<f32>,
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// Detections from the `[1, 4 + classes + 32, anchors]` head: confidence filter,
/// class-agnostic greedy NMS (highest score first), at most `max_detections`.
pub fn decode(head: &Tensor, confidence: f32, iou_threshold: f32, max_detections: usize) -> Vec<Detection> {
    let (rows, anchors) = (head.shape[1], head.shape[2]);
    let classes = rows - 4 - MASK_COEFFICIENTS;
    let at = |row: usize, anchor: usize| head.data[row * anchors + anchor];
    let mut candidates: Vec<Detection> = (0..anchors)
        .filter_map(|a| {
            let score = (0..classes).map(|c| at(4 + c, a)).fold(f32::NEG_INFINITY, f32::max);
            (score > confidence).then(|| {
                let (cx, cy, w, h) = (at(0, a), at(1, a), at(2, a), at(3, a));
                Detection {
                    bbox: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
                    score,
                    coefficients: (0..MASK_COEFFICIENTS).map(|k| at(4 + classes + k, a)).collect(),
                }
            })
        })
        .collect();
    // Stable: equal scores keep anchor order.
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Detection> = Vec::new();
    for candidate in candidates {
        if kept.len() == max_detections {
            break;
        }
        if kept.iter().all(|k| iou(&k.bbox, &candidate.bbox) <= iou_threshold) {
            kept.push(candidate);
        }
    }
    kept
}

/// FastSAM's full-image box rule on a `size`×`size` input: box edges within 20 px of
/// the border snap onto it (kept for the masks, as FastSAM edits them in place), and a
/// box then overlapping the whole input above IoU 0.9 becomes the whole input.
pub fn apply_full_image_rule(detections: &mut [Detection], size: usize) {
    let s = size as f32;
    let full = [0.0, 0.0, s, s];
    for detection in detections {
        let b = &mut detection.bbox;
        if b[0] < BORDER_SNAP {
            b[0] = 0.0;
        }
        if b[1] < BORDER_SNAP {
            b[1] = 0.0;
        }
        if b[2] > s - BORDER_SNAP {
            b[2] = s;
        }
        if b[3] > s - BORDER_SNAP {
            b[3] = s;
        }
        if iou(&full, b) > FULL_IMAGE_IOU {
            *b = full;
        }
    }
}

/// Full-resolution masks of `detections` over a `width`×`height` image: prototypes
/// (`[1, 32, mh, mw]`) combined by each detection's coefficients, letterbox padding
/// cropped, bilinear upsampling (half-pixel centres) to the image, cropped to the box
/// mapped back to image pixels, logits > 0. Each mask is its pixel indices.
pub fn masks(
    prototypes: &Tensor,
    detections: &[Detection],
    placement: &Letterbox,
    width: usize,
    height: usize,
) -> Candidates {
    let (mh, mw) = (prototypes.shape[2], prototypes.shape[3]);
    let plane = mh * mw;
    // The image's part of the prototype map (Ultralytics' `scale_masks`).
    let gain = (mh as f32 / height as f32).min(mw as f32 / width as f32);
    let pad = ((mw as f32 - width as f32 * gain) / 2.0, (mh as f32 - height as f32 * gain) / 2.0);
    let (top, left) = ((pad.1 - 0.1).round().max(0.0) as usize, (pad.0 - 0.1).round().max(0.0) as usize);
    let bottom = mh.saturating_sub((pad.1 + 0.1).round().max(0.0) as usize).max(top + 1);
    let right = mw.saturating_sub((pad.0 + 0.1).round().max(0.0) as usize).max(left + 1);
    let (ch, cw) = (bottom - top, right - left);
    let offset = |samples: Vec<(usize, usize, f32)>, by: usize| -> Vec<(usize, usize, f32)> {
        samples.into_iter().map(|(low, high, f)| (low + by, high + by, f)).collect()
    };
    let (xs, ys) = (offset(axis(width, cw), left), offset(axis(height, ch), top));
    let mut candidates = Candidates::new(width, height);
    let mut logits = vec![0.0f32; plane];
    for detection in detections {
        // The box in image pixels (Ultralytics' `scale_boxes`, clipped).
        let (px, py) = (placement.pad.0 as f32, placement.pad.1 as f32);
        let b = detection.bbox;
        let x1 = ((b[0] - px) / placement.gain).clamp(0.0, width as f32);
        let y1 = ((b[1] - py) / placement.gain).clamp(0.0, height as f32);
        let x2 = ((b[2] - px) / placement.gain).clamp(0.0, width as f32);
        let y2 = ((b[3] - py) / placement.gain).clamp(0.0, height as f32);
        // Pixels c with x1 <= c < x2 (Ultralytics' `crop_mask`).
        let (cx0, cx1) = (x1.ceil() as usize, (x2.ceil() as usize).min(width));
        let (cy0, cy1) = (y1.ceil() as usize, (y2.ceil() as usize).min(height));
        if cx0 >= cx1 || cy0 >= cy1 {
            continue;
        }
        logits.iter_mut().for_each(|v| *v = 0.0);
        for (k, &c) in detection.coefficients.iter().enumerate() {
            let proto = &prototypes.data[k * plane..(k + 1) * plane];
            logits.iter_mut().zip(proto).for_each(|(l, p)| *l += c * p);
        }
        let mut mask = Vec::new();
        for (y, &(y0, y1, fy)) in ys.iter().enumerate().take(cy1).skip(cy0) {
            for (x, &(x0, x1, fx)) in xs.iter().enumerate().take(cx1).skip(cx0) {
                let top = logits[y0 * mw + x0] * (1.0 - fx) + logits[y0 * mw + x1] * fx;
                let bottom = logits[y1 * mw + x0] * (1.0 - fx) + logits[y1 * mw + x1] * fx;
                if top * (1.0 - fy) + bottom * fy > 0.0 {
                    mask.push((y * width + x) as u32);
                }
            }
        }
        if !mask.is_empty() {
            candidates.masks.push(mask);
        }
    }
    candidates
}

/// The FastSAM annotator over a loaded model.
#[derive(Debug)]
pub struct FastSam {
    config: FastSamConfig,
    runner: Box<dyn ModelRunner>,
    input: String,
    /// Indices of the detection head and the prototypes among the outputs.
    head: usize,
    prototypes: usize,
}

impl FastSam {
    /// Wraps `runner`, checking it has FastSAM's layout at `config.image_size`: one input
    /// `[1, 3, S, S]`; a detection head `[1, 4 + classes + 32, anchors]` and prototypes
    /// `[1, 32, S/4, S/4]`.
    pub fn new(config: FastSamConfig, runner: Box<dyn ModelRunner>) -> Result<Self> {
        let s = config.image_size;
        let model = config.model.display().to_string();
        let input_shape = [1, 3, s, s];
        let [input] = runner.inputs() else {
            return Err(Error::shape(
                format!("{model} inputs"),
                format!("one input [1, 3, {s}, {s}]"),
                describe(runner.inputs()),
            ));
        };
        if !input.accepts(&input_shape) {
            return Err(Error::shape(format!("{model} input"), format!("[1, 3, {s}, {s}]"), input));
        }
        let outputs = runner.outputs();
        let expected_outputs =
            format!("a head [1, 4 + classes + 32, anchors] and prototypes [1, 32, {}, {}]", s / 4, s / 4);
        let head = outputs.iter().position(|o| o.shape.len() == 3);
        let prototypes = outputs.iter().position(|o| o.shape.len() == 4);
        let (Some(head), Some(prototypes), 2) = (head, prototypes, outputs.len()) else {
            return Err(Error::shape(format!("{model} outputs"), expected_outputs, describe(outputs)));
        };
        let proto_shape = [1, MASK_COEFFICIENTS, s / PROTOTYPE_STRIDE, s / PROTOTYPE_STRIDE];
        let head_rows = outputs[head].shape[1];
        if !outputs[prototypes].accepts(&proto_shape)
            || outputs[head].shape[0].is_some_and(|b| b != 1)
            || head_rows.is_some_and(|r| r < 4 + 1 + MASK_COEFFICIENTS)
        {
            return Err(Error::shape(format!("{model} outputs"), expected_outputs, describe(outputs)));
        }
        let input = input.name.clone();
        Ok(Self { config, runner, input, head, prototypes })
    }

    /// Every candidate mask of `image` (FastSAM's "everything" mode).
    pub fn candidates(&self, image: &RgbImage) -> Result<Candidates> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let s = self.config.image_size;
        let (input, placement) = letterbox(image, s);
        let outputs = self.runner.run(&[(&self.input, &input)])?;
        let model = self.config.model.display().to_string();
        let (head, prototypes) = (&outputs[self.head], &outputs[self.prototypes]);
        let proto_shape = [1, MASK_COEFFICIENTS, s / PROTOTYPE_STRIDE, s / PROTOTYPE_STRIDE];
        if prototypes.shape != proto_shape {
            return Err(Error::shape(
                format!("{model} prototypes"),
                format!("{proto_shape:?}"),
                format!("{:?}", prototypes.shape),
            ));
        }
        if head.shape.len() != 3 || head.shape[0] != 1 || head.shape[1] < 4 + 1 + MASK_COEFFICIENTS {
            return Err(Error::shape(
                format!("{model} detection head"),
                "[1, 4 + classes + 32, anchors]",
                format!("{:?}", head.shape),
            ));
        }
        if let Some(bad) = head.data.iter().chain(&prototypes.data).find(|v| !v.is_finite()) {
            return Err(Error::InvalidInput(format!("{model} produced a non-finite value ({bad})")));
        }
        let mut detections = decode(head, self.config.confidence, self.config.iou, self.config.max_detections);
        apply_full_image_rule(&mut detections, s);
        Ok(masks(prototypes, &detections, &placement, w, h))
    }
}

impl Annotator for FastSam {
    fn annotate(&self, image: &RgbImage, _: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if !has_positive(prompts) {
            return Ok(Mask::filled(w, h, Label::Unknown));
        }
        let candidates = self.candidates(image)?;
        let points = prompt_points(prompts, w, h, self.config.negative_top_fraction, self.config.swath_prompts);
        self.config.outside.mask(w, h, &select(&candidates, &points))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::model::TensorSpec;

    /// A runner with fixed outputs, for layout checks without a runtime.
    #[derive(Debug)]
    struct Fixed {
        inputs: Vec<TensorSpec>,
        outputs: Vec<TensorSpec>,
    }

    impl ModelRunner for Fixed {
        fn inputs(&self) -> &[TensorSpec] {
            &self.inputs
        }
        fn outputs(&self) -> &[TensorSpec] {
            &self.outputs
        }
        fn run(&self, _: &[(&str, &Tensor)]) -> Result<Vec<Tensor>> {
            Err(Error::InvalidInput("not run in these tests".into()))
        }
    }

    fn spec(name: &str, shape: &[Option<usize>]) -> TensorSpec {
        TensorSpec { name: name.into(), shape: shape.to_vec() }
    }

    fn fastsam_layout(size: usize) -> Fixed {
        Fixed {
            inputs: vec![spec("images", &[Some(1), Some(3), Some(size), Some(size)])],
            outputs: vec![
                spec("output0", &[Some(1), Some(37), None]),
                spec("output1", &[Some(1), Some(32), Some(size / 4), Some(size / 4)]),
            ],
        }
    }

    #[test]
    fn letterbox_centres_and_pads_like_ultralytics() {
        // 4×2 into 8: gain 2, 8×4 inside, 2 rows of padding above and below.
        let image = RgbImage::from_fn(4, 2, |x, _| imost_core::image::Rgb([(x * 60) as u8, 0, 255]));
        let (input, placement) = letterbox(&image, 8);
        assert_eq!(placement, Letterbox { gain: 2.0, pad: (0, 2), resized: (8, 4) });
        assert_eq!(input.shape, [1, 3, 8, 8]);
        let red = |x: usize, y: usize| input.data[y * 8 + x] * 255.0;
        assert!((red(0, 0) - 114.0).abs() < 1e-3, "padding is grey 114");
        assert!((red(0, 2) - 0.0).abs() < 1e-3, "left edge clamps to the first column");
        // Output column 1 samples source x = 0.25: 0.75·0 + 0.25·60.
        assert!((red(1, 2) - 15.0).abs() < 1e-3, "{}", red(1, 2));
        assert!((red(7, 5) - 180.0).abs() < 1e-3);
        assert!((input.data[2 * 64 + 3 * 8 + 4] - 1.0).abs() < 1e-6, "blue is 255 → 1");
        assert_eq!(Letterbox::new(640, 480, 1024), Letterbox { gain: 1.6, pad: (0, 128), resized: (1024, 768) });
    }

    fn head(anchors: &[([f32; 4], f32, usize)]) -> Tensor {
        let n = anchors.len();
        let mut data = vec![0.0; 37 * n];
        for (a, (box_, score, proto)) in anchors.iter().enumerate() {
            for (row, v) in box_.iter().chain([score]).enumerate() {
                data[row * n + a] = *v;
            }
            data[(5 + proto) * n + a] = 1.0;
        }
        Tensor { shape: vec![1, 37, n], data }
    }

    #[test]
    fn decode_filters_by_confidence_and_suppresses_overlaps() {
        let detections = decode(
            &head(&[
                ([10.0, 10.0, 10.0, 10.0], 0.5, 0),
                ([10.5, 10.0, 10.0, 10.0], 0.9, 1), // overlaps anchor 0 at IoU 0.9: wins
                ([40.0, 40.0, 4.0, 4.0], 0.4, 2),   // at the threshold: dropped
                ([60.0, 60.0, 4.0, 4.0], 0.45, 3),
            ]),
            0.4,
            0.8,
            300,
        );
        let boxes: Vec<[f32; 4]> = detections.iter().map(|d| d.bbox).collect();
        assert_eq!(boxes, [[5.5, 5.0, 15.5, 15.0], [58.0, 58.0, 62.0, 62.0]]);
        assert_eq!(detections[0].coefficients[1], 1.0);
        assert_eq!(detections[1].score, 0.45);
        // At IoU 0.95 both overlapping boxes survive; max_detections keeps the best.
        let loose = head(&[([10.0, 10.0, 10.0, 10.0], 0.5, 0), ([10.5, 10.0, 10.0, 10.0], 0.9, 1)]);
        assert_eq!(decode(&loose, 0.4, 0.95, 300).len(), 2);
        assert_eq!(decode(&loose, 0.4, 0.95, 1)[0].score, 0.9);
    }

    #[test]
    fn the_full_image_rule_snaps_borders_then_widens_near_full_boxes() {
        let detection = |bbox| Detection { bbox, score: 1.0, coefficients: vec![] };
        let mut detections = vec![
            detection([25.0, 25.0, 1000.0, 1000.0]),
            detection([10.0, 300.0, 500.0, 1010.0]),
            detection([30.0, 30.0, 990.0, 990.0]),
        ];
        apply_full_image_rule(&mut detections, 1024);
        assert_eq!(detections[0].bbox, [0.0, 0.0, 1024.0, 1024.0], "IoU 0.907 with the whole input");
        assert_eq!(detections[1].bbox, [0.0, 300.0, 500.0, 1024.0], "edges near the border snap");
        assert_eq!(detections[2].bbox, [30.0, 30.0, 990.0, 990.0], "IoU 0.88: unchanged");
    }

    #[test]
    fn masks_crop_the_padding_upsample_and_crop_to_the_box() {
        // An 8×4 image letterboxed to 16: gain 2, 4 rows of padding; prototypes 4×4 at
        // stride 4 hold the image in rows 1..3. Prototype 0 is + in column 0 only.
        let placement = Letterbox::new(8, 4, 16);
        assert_eq!(placement.pad, (0, 4));
        let mut data = vec![-10.0; 32 * 16];
        for row in 0..4 {
            data[row * 4] = 10.0;
        }
        let prototypes = Tensor { shape: vec![1, 32, 4, 4], data };
        let mut one_hot = vec![0.0; 32];
        one_hot[0] = 1.0;
        let whole = Detection { bbox: [0.0, 0.0, 16.0, 16.0], score: 1.0, coefficients: one_hot.clone() };
        // Upsampling ×2: image columns 0 and 1 are +, 2 onwards − (column 2 samples 0.75 of column 1).
        let candidates = masks(&prototypes, &[whole], &placement, 8, 4);
        assert_eq!(candidates.masks, [vec![0, 1, 8, 9, 16, 17, 24, 25]]);
        // A box over input x 2..16 is image x 1..8: column 0 is cropped away.
        let cropped = Detection { bbox: [2.0, 0.0, 16.0, 16.0], score: 1.0, coefficients: one_hot };
        assert_eq!(masks(&prototypes, &[cropped], &placement, 8, 4).masks, [vec![1, 9, 17, 25]]);
    }

    #[test]
    fn models_of_another_layout_are_refused_naming_both_shapes() {
        let config = FastSamConfig { image_size: 64, ..FastSamConfig::with_model("m.onnx") };
        assert!(FastSam::new(config.clone(), Box::new(fastsam_layout(64))).is_ok());
        let message = FastSam::new(config.clone(), Box::new(fastsam_layout(128))).unwrap_err().to_string();
        assert!(message.contains("[1, 3, 64, 64]") && message.contains("`images` [1, 3, 128, 128]"), "{message}");
        let mut no_prototypes = fastsam_layout(64);
        no_prototypes.outputs.pop();
        let message = FastSam::new(config.clone(), Box::new(no_prototypes)).unwrap_err().to_string();
        assert!(
            message.contains("prototypes [1, 32, 16, 16]") && message.contains("`output0` [1, 37, ?]"),
            "{message}"
        );
        let mut two_inputs = fastsam_layout(64);
        two_inputs.inputs.push(spec("extra", &[Some(1)]));
        assert!(FastSam::new(config, Box::new(two_inputs)).unwrap_err().to_string().contains("`extra` [1]"));
    }

    #[test]
    fn bad_settings_are_config_errors_at_their_key() {
        let ctx = BuildContext { seed: 0, feature_channels: 1 };
        let key = |c: FastSamConfig| c.build(&ctx).err().map(|e| e.key);
        let base = FastSamConfig::with_model("absent.onnx");
        assert_eq!(key(FastSamConfig { image_size: 100, ..base.clone() }), Some("image_size".into()));
        assert_eq!(key(FastSamConfig { confidence: 1.5, ..base.clone() }), Some("confidence".into()));
        assert_eq!(key(FastSamConfig { iou: f32::NAN, ..base.clone() }), Some("iou".into()));
        assert_eq!(key(FastSamConfig { max_detections: 0, ..base.clone() }), Some("max_detections".into()));
        // This crate links no runtime: the error says which feature to build with.
        let error = base.build(&ctx).err().expect("no runtime is linked here");
        assert_eq!(error.key, "runtime");
        assert!(error.to_string().contains("--features ort"), "{error}");
        let parsed: FastSamConfig = toml::from_str("model = \"m.onnx\"\nruntime = \"tch\"").unwrap();
        assert_eq!(parsed.runtime, Runtime::Tch);
        assert!(toml::from_str::<FastSamConfig>("model = \"m.onnx\"\nruntime = \"tensorflow\"").is_err());
    }
}

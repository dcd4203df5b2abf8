//! Overlays: a test image, its ground truth (none for a `--look-at` picture), the
//! prediction and its confidence side by side, and a train image with its footprint
//! prompts, the annotator's mask and the ground truth.

use std::path::Path;

use imost_core::image::Rgb;
use imost_core::{Error, FootprintPrompts, Label, Mask, Result, RgbImage, ScoreMap};

/// Ground truth in purple, when there is one, and prediction in green (the paper's
/// colours), beside the image, then, when given, the confidence map: orange where the
/// learner has seen nothing alike.
pub fn write_overlay(
    path: &Path,
    image: &RgbImage,
    truth: Option<&Mask>,
    prediction: &ScoreMap,
    confidence: Option<&ScoreMap>,
) -> Result<()> {
    let (w, h) = (image.width(), image.height());
    let panels = 2 + u32::from(truth.is_some()) + u32::from(confidence.is_some());
    let prediction_at = if truth.is_some() { 2 * w } else { w };
    let mut out = RgbImage::new(panels * w, h);
    for y in 0..h {
        for x in 0..w {
            let pixel = image.get_pixel(x, y).0;
            out.put_pixel(x, y, Rgb(pixel));
            let (xs, ys) = (x as usize, y as usize);
            if let Some(truth) = truth {
                out.put_pixel(w + x, y, Rgb(truth_tint(pixel, truth.get(xs, ys))));
            }
            let score = prediction.get(xs, ys).clamp(0.0, 1.0);
            let mut pred = blend(pixel, [40, 220, 60], 0.65 * score);
            // Mark the 0.5 decision boundary.
            let above = |xx: usize, yy: usize| prediction.get(xx, yy) >= 0.5;
            if (xs + 1 < w as usize && above(xs, ys) != above(xs + 1, ys))
                || (ys + 1 < h as usize && above(xs, ys) != above(xs, ys + 1))
            {
                pred = [255, 255, 255];
            }
            out.put_pixel(prediction_at + x, y, Rgb(pred));
            if let Some(confidence) = confidence {
                // Unfamiliar (confidence 0) in orange over the darkened image.
                let c = confidence.get(xs, ys).clamp(0.0, 1.0);
                let dark = pixel.map(|v| v / 3);
                out.put_pixel(prediction_at + w + x, y, Rgb(blend(dark, [255, 140, 0], 1.0 - c)));
            }
        }
    }
    out.save(path).map_err(|e| Error::parse(path, None, None, format!("cannot write overlay: {e}")))
}

/// A train frame's supervision, side by side: the image with the footprint swath tinted
/// and the prompt points marked (white positive, red negative), the annotator's mask
/// (green traversable, dark not traversable, grey unknown) and, when the walk has it, the
/// ground truth in purple.
pub fn write_annotation_overlay(
    path: &Path,
    image: &RgbImage,
    prompts: &FootprintPrompts,
    mask: &Mask,
    truth: Option<&Mask>,
) -> Result<()> {
    let (w, h) = (image.width(), image.height());
    let panels = if truth.is_some() { 3 } else { 2 };
    let mut out = RgbImage::new(panels * w, h);
    let same_size = |m: &Mask| (m.width(), m.height()) == (w as usize, h as usize);
    if !same_size(mask) {
        return Err(Error::InvalidInput(format!(
            "annotation overlay {}: the mask is {}×{}, the image {w}×{h}",
            path.display(),
            mask.width(),
            mask.height()
        )));
    }
    for y in 0..h {
        for x in 0..w {
            let pixel = image.get_pixel(x, y).0;
            let (xs, ys) = (x as usize, y as usize);
            let swath = same_size(&prompts.swath) && prompts.swath.get(xs, ys) == Label::Traversable;
            out.put_pixel(x, y, Rgb(if swath { blend(pixel, [255, 255, 255], 0.3) } else { pixel }));
            let annotated = match mask.get(xs, ys) {
                Label::Traversable => blend(pixel, [40, 220, 60], 0.6),
                Label::NotTraversable => blend(pixel, [0, 0, 0], 0.5),
                Label::Unknown => blend(pixel, [128, 128, 128], 0.7),
            };
            out.put_pixel(w + x, y, Rgb(annotated));
            if let Some(truth) = truth.filter(|t| same_size(t)) {
                out.put_pixel(2 * w + x, y, Rgb(truth_tint(pixel, truth.get(xs, ys))));
            }
        }
    }
    for point in &prompts.points {
        let colour = if point.positive { [255, 255, 255] } else { [230, 30, 30] };
        let (cx, cy) = (point.x.floor() as i64, point.y.floor() as i64);
        for (dx, dy) in (-1..=1).flat_map(|dx| (-1..=1).map(move |dy| (dx, dy))) {
            let (x, y) = (cx + dx, cy + dy);
            if (0..i64::from(w)).contains(&x) && (0..i64::from(h)).contains(&y) {
                out.put_pixel(x as u32, y as u32, Rgb(colour));
            }
        }
    }
    out.save(path).map_err(|e| Error::parse(path, None, None, format!("cannot write overlay: {e}")))
}

/// Ground truth as every overlay shows it: purple traversable, darkened not
/// traversable, greyed unknown.
fn truth_tint(pixel: [u8; 3], label: Label) -> [u8; 3] {
    match label {
        Label::Traversable => blend(pixel, [160, 60, 200], 0.55),
        Label::NotTraversable => blend(pixel, [0, 0, 0], 0.3),
        Label::Unknown => blend(pixel, [128, 128, 128], 0.6),
    }
}

fn blend(pixel: [u8; 3], colour: [u8; 3], alpha: f32) -> [u8; 3] {
    std::array::from_fn(|c| (f32::from(pixel[c]) * (1.0 - alpha) + f32::from(colour[c]) * alpha).round() as u8)
}

/// A contact sheet of a walk: one row per scene, `per_scene` train frames evenly spread,
/// each shown as the image and the image with its ground truth tinted purple.
pub fn write_contact_sheet(path: &Path, walk: &imost_core::walk::Walk, per_scene: usize) -> Result<()> {
    // Scenes with train frames: a probe-only scene (never visited) has nothing to show.
    let scenes: Vec<String> =
        walk.scenes().into_iter().filter(|s| walk.train_frames().any(|f| &f.scene == s)).collect();
    let (w, h) = (walk.meta.camera.width, walk.meta.camera.height);
    let cols = per_scene.max(1) as u32;
    let mut sheet = RgbImage::new(cols * 2 * w, h * scenes.len() as u32);
    for (row, scene) in scenes.iter().enumerate() {
        let frames: Vec<_> = walk.train_frames().filter(|f| &f.scene == scene).collect();
        for col in 0..cols as usize {
            let Some(frame) = frames.get(((col as f64 + 0.5) / cols as f64 * frames.len() as f64) as usize) else {
                continue;
            };
            let image = walk.load_image(frame)?;
            let truth = walk.load_mask(frame)?;
            let (x0, y0) = (col as u32 * 2 * w, row as u32 * h);
            for y in 0..h {
                for x in 0..w {
                    let pixel = image.get_pixel(x, y).0;
                    sheet.put_pixel(x0 + x, y0 + y, Rgb(pixel));
                    let tinted = match truth.as_ref().map(|t| t.get(x as usize, y as usize)) {
                        Some(Label::Traversable) => blend(pixel, [160, 60, 200], 0.55),
                        _ => pixel,
                    };
                    sheet.put_pixel(x0 + w + x, y0 + y, Rgb(tinted));
                }
            }
        }
    }
    sheet.save(path).map_err(|e| Error::parse(path, None, None, format!("cannot write the contact sheet: {e}")))
}

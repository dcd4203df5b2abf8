//! Prediction overlays: the test image, ground truth and prediction side by side.

use std::path::Path;

use imost_core::image::Rgb;
use imost_core::{Error, Label, Mask, Result, RgbImage, ScoreMap};

/// Ground truth in purple and prediction in green (the paper's colours), beside the image.
pub fn write_overlay(path: &Path, image: &RgbImage, truth: &Mask, prediction: &ScoreMap) -> Result<()> {
    let (w, h) = (image.width(), image.height());
    let mut out = RgbImage::new(3 * w, h);
    for y in 0..h {
        for x in 0..w {
            let pixel = image.get_pixel(x, y).0;
            out.put_pixel(x, y, Rgb(pixel));
            let (xs, ys) = (x as usize, y as usize);
            let gt = match truth.get(xs, ys) {
                Label::Traversable => blend(pixel, [160, 60, 200], 0.55),
                Label::NotTraversable => blend(pixel, [0, 0, 0], 0.3),
                Label::Unknown => blend(pixel, [128, 128, 128], 0.6),
            };
            out.put_pixel(w + x, y, Rgb(gt));
            let score = prediction.get(xs, ys).clamp(0.0, 1.0);
            let mut pred = blend(pixel, [40, 220, 60], 0.65 * score);
            // Mark the 0.5 decision boundary.
            let above = |xx: usize, yy: usize| prediction.get(xx, yy) >= 0.5;
            if (xs + 1 < w as usize && above(xs, ys) != above(xs + 1, ys))
                || (ys + 1 < h as usize && above(xs, ys) != above(xs, ys + 1))
            {
                pred = [255, 255, 255];
            }
            out.put_pixel(2 * w + x, y, Rgb(pred));
        }
    }
    out.save(path).map_err(|e| Error::parse(path, None, None, format!("cannot write overlay: {e}")))
}

fn blend(pixel: [u8; 3], colour: [u8; 3], alpha: f32) -> [u8; 3] {
    std::array::from_fn(|c| (f32::from(pixel[c]) * (1.0 - alpha) + f32::from(colour[c]) * alpha).round() as u8)
}

/// A contact sheet of a walk: one row per scene, `per_scene` train frames evenly spread,
/// each shown as the image and the image with its ground truth tinted purple.
pub fn write_contact_sheet(path: &Path, walk: &imost_core::walk::Walk, per_scene: usize) -> Result<()> {
    let scenes = walk.scenes();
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

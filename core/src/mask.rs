//! Per-pixel labels (traversable / not / unknown) and per-pixel scores.

use std::path::Path;

use crate::error::{Error, Result};

/// The label of one pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum Label {
    /// Known not traversable.
    NotTraversable = 0,
    /// Known traversable.
    Traversable = 1,
    /// No supervision: ignored by metrics; learners decide how to treat it.
    Unknown = 2,
}

/// A label per pixel, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    width: usize,
    height: usize,
    labels: Vec<Label>,
}

impl Mask {
    /// A mask with every pixel set to `label`.
    pub fn filled(width: usize, height: usize, label: Label) -> Self {
        Self { width, height, labels: vec![label; width * height] }
    }

    /// Wraps row-major labels; fails when the length does not match.
    pub fn new(width: usize, height: usize, labels: Vec<Label>) -> Result<Self> {
        if labels.len() != width * height {
            return Err(Error::shape("mask", format!("{width}×{height} labels"), format!("{} labels", labels.len())));
        }
        Ok(Self { width, height, labels })
    }

    /// Reads a ground-truth mask in the walk format: 8-bit PNG, 255 traversable,
    /// 0 not, every other value unknown (ignored).
    pub fn read_ground_truth(path: &Path) -> Result<Self> {
        let decoded = image::open(path).map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => Error::parse(path, None, None, format!("cannot decode mask: {other}")),
        })?;
        let gray = decoded.to_luma8();
        let labels = gray
            .as_raw()
            .iter()
            .map(|&v| match v {
                255 => Label::Traversable,
                0 => Label::NotTraversable,
                _ => Label::Unknown,
            })
            .collect();
        Self::new(gray.width() as usize, gray.height() as usize, labels)
    }

    /// Writes the mask in the walk's ground-truth encoding (255 / 0 / 128).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let bytes = self
            .labels
            .iter()
            .map(|l| match l {
                Label::Traversable => 255,
                Label::NotTraversable => 0,
                Label::Unknown => 128,
            })
            .collect();
        let img = image::GrayImage::from_raw(self.width as u32, self.height as u32, bytes)
            .ok_or_else(|| Error::InvalidInput("mask buffer does not match its size".into()))?;
        img.save(path).map_err(|e| Error::parse(path, None, None, format!("cannot write mask: {e}")))
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn labels(&self) -> &[Label] {
        &self.labels
    }

    pub fn labels_mut(&mut self) -> &mut [Label] {
        &mut self.labels
    }

    pub fn get(&self, x: usize, y: usize) -> Label {
        self.labels[y * self.width + x]
    }

    pub fn set(&mut self, x: usize, y: usize, label: Label) {
        self.labels[y * self.width + x] = label;
    }

    /// Number of pixels carrying `label`.
    pub fn count(&self, label: Label) -> usize {
        self.labels.iter().filter(|&&l| l == label).count()
    }
}

/// A score per pixel in [0, 1] (traversability) or ≥ 0 (reconstruction error), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreMap {
    width: usize,
    height: usize,
    values: Vec<f32>,
}

impl ScoreMap {
    /// Wraps row-major values; fails when the length does not match.
    pub fn new(width: usize, height: usize, values: Vec<f32>) -> Result<Self> {
        if values.len() != width * height {
            return Err(Error::shape(
                "score map",
                format!("{width}×{height} values"),
                format!("{} values", values.len()),
            ));
        }
        Ok(Self { width, height, values })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// The values, row-major, without a copy.
    pub fn into_values(self) -> Vec<f32> {
        self.values
    }

    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.values[y * self.width + x]
    }

    /// Writes a map of scores in [0, 1] as a 16-bit grey PNG (0 → 0, 1 → 65535, values
    /// outside clamped), so another tool reads the scores to 1/65535 rather than from an
    /// overlay's tint.
    pub fn write_png16(&self, path: &Path) -> Result<()> {
        let levels = self.values.iter().map(|v| (v.clamp(0.0, 1.0) * 65535.0).round() as u16).collect();
        let img =
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(self.width as u32, self.height as u32, levels)
                .ok_or_else(|| Error::InvalidInput("score buffer does not match its size".into()))?;
        img.save(path).map_err(|e| Error::parse(path, None, None, format!("cannot write scores: {e}")))
    }
}

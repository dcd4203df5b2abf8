//! Dense feature maps: C×H×W, one feature vector per pixel.

use crate::error::{Error, Result};

/// A dense feature map in channel-major (C×H×W) order, at image resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    channels: usize,
    height: usize,
    width: usize,
    data: Vec<f32>,
}

impl FeatureMap {
    /// Wraps `data` (C×H×W, channel-major); fails when the length does not match.
    pub fn new(channels: usize, height: usize, width: usize, data: Vec<f32>) -> Result<Self> {
        let expected = channels * height * width;
        if data.len() != expected {
            return Err(Error::shape(
                "feature map",
                format!("{channels}×{height}×{width} = {expected} values"),
                format!("{} values", data.len()),
            ));
        }
        Ok(Self { channels, height, width, data })
    }

    /// A map of zeros.
    pub fn zeros(channels: usize, height: usize, width: usize) -> Self {
        Self { channels, height, width, data: vec![0.0; channels * height * width] }
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn width(&self) -> usize {
        self.width
    }

    /// This map with `constants.len()` channels more, each holding its value on every
    /// pixel (a context the same for the whole image).
    pub fn with_constant_channels(&self, constants: &[f32]) -> FeatureMap {
        let plane = self.pixel_count();
        let mut data = Vec::with_capacity(self.data.len() + constants.len() * plane);
        data.extend_from_slice(&self.data);
        for &value in constants {
            data.extend(std::iter::repeat_n(value, plane));
        }
        Self { channels: self.channels + constants.len(), height: self.height, width: self.width, data }
    }

    /// Each channel's mean over the pixels (zeros for an empty map).
    pub fn channel_means(&self) -> Vec<f32> {
        let plane = self.pixel_count().max(1) as f64;
        (0..self.channels)
            .map(|c| (self.channel(c).iter().map(|&v| f64::from(v)).sum::<f64>() / plane) as f32)
            .collect()
    }

    /// Number of pixels, H·W.
    pub fn pixel_count(&self) -> usize {
        self.height * self.width
    }

    /// All values, channel-major.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// One channel as an H·W row-major plane.
    pub fn channel(&self, c: usize) -> &[f32] {
        let plane = self.pixel_count();
        &self.data[c * plane..(c + 1) * plane]
    }

    /// One channel, mutable.
    pub fn channel_mut(&mut self, c: usize) -> &mut [f32] {
        let plane = self.pixel_count();
        &mut self.data[c * plane..(c + 1) * plane]
    }

    /// The feature vector of pixel `index` (row-major), copied into `out`.
    pub fn pixel_into(&self, index: usize, out: &mut [f32]) {
        let plane = self.pixel_count();
        for (c, value) in out.iter_mut().enumerate().take(self.channels) {
            *value = self.data[c * plane + index];
        }
    }

    /// Pixel-major (H·W×C) copy, the layout learners consume.
    pub fn to_pixel_major(&self) -> Vec<f32> {
        let plane = self.pixel_count();
        let mut out = vec![0.0; self.data.len()];
        for c in 0..self.channels {
            let src = &self.data[c * plane..(c + 1) * plane];
            for (p, &v) in src.iter().enumerate() {
                out[p * self.channels + c] = v;
            }
        }
        out
    }

    /// A 1 × n map of `rows`, each one pixel's `channels` features (the inverse of
    /// [`to_pixel_major`](Self::to_pixel_major) for a row of pixels): how stored pixel
    /// samples are fed to a learner.
    pub fn from_pixel_rows<'a>(channels: usize, rows: impl ExactSizeIterator<Item = &'a [f32]>) -> Result<Self> {
        let n = rows.len();
        let mut data = vec![0.0f32; n * channels];
        for (pixel, row) in rows.enumerate() {
            if row.len() != channels {
                return Err(crate::Error::shape("pixel row", channels, row.len()));
            }
            for (c, &v) in row.iter().enumerate() {
                data[c * n + pixel] = v;
            }
        }
        Self::new(channels, 1, n, data)
    }

    /// Fails when the map is not at `image`'s resolution (annotators that read both).
    pub fn check_size_of(&self, image: &image::RgbImage) -> Result<()> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if (self.width, self.height) == (w, h) {
            return Ok(());
        }
        Err(Error::shape("feature map", format!("{w}×{h} (the image)"), format!("{}×{}", self.width, self.height)))
    }

    /// Fails when any value is NaN or infinite, naming the first one.
    pub fn check_finite(&self) -> Result<()> {
        // A branch-free pass per chunk (it vectorises; `position` alone does not, and this
        // check runs on every map the learner and the refiner read), then the place.
        let clean = self.data.chunks(4096).all(|chunk| !chunk.iter().fold(false, |bad, v| bad | !v.is_finite()));
        if clean {
            return Ok(());
        }
        match self.data.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => {
                let plane = self.pixel_count().max(1);
                Err(Error::InvalidInput(format!(
                    "feature map holds a non-finite value {} at channel {}, pixel {}",
                    self.data[i],
                    i / plane,
                    i % plane
                )))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chunked check finds a bad value in any chunk, the last and ragged one too, and
    /// names the first: its channel and pixel.
    #[test]
    fn a_non_finite_value_is_found_and_placed_wherever_it_is() {
        let (channels, height, width) = (3, 50, 70);
        let clean = FeatureMap::new(channels, height, width, (0..10_500).map(|i| i as f32 * 0.5).collect()).unwrap();
        assert!(clean.check_finite().is_ok());
        for (at, bad) in [(0, f32::NAN), (4095, f32::INFINITY), (4096, f32::NEG_INFINITY), (10_499, f32::NAN)] {
            let mut data = clean.data().to_vec();
            data[at] = bad;
            if at > 0 {
                data[at - 1] = f32::MAX;
            }
            let message =
                FeatureMap::new(channels, height, width, data).unwrap().check_finite().unwrap_err().to_string();
            let plane = height * width;
            assert!(message.contains(&format!("channel {}, pixel {}", at / plane, at % plane)), "{at}: {message}");
        }
    }
}

//! `lab_texture`: the embedded dense descriptor, no model file needed. Per pixel:
//! CIELAB smoothed at a few scales, oriented gradient energies of L* at a few scales
//! (a steerable first-derivative filter bank), and the local contrast of L*.

use imost_core::config::{BuildContext, ExtractorConfig};
use imost_core::{ConfigError, FeatureExtractor, FeatureMap, Result, RgbImage};

use crate::blur::gaussian;
use crate::lab::rgb_to_lab;

/// `kind = "lab_texture"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabTextureConfig {
    /// σ (pixels) at which L*, a*, b* are smoothed, three channels each. Default
    /// [1.0, 4.0]: pixel colour and the colour of its neighbourhood.
    pub colour_scales: Vec<f32>,
    /// σ (pixels) of the derivative filters, four orientation channels each. Default
    /// [1.0, 2.0, 4.0]: fine grain to coarse pattern, an octave apart.
    pub texture_scales: Vec<f32>,
    /// Energies are averaged over σ = `energy_window` × the filter's σ. Default 2.0.
    pub energy_window: f32,
    /// σ (pixels) of the window of the local L* contrast channel; 0 drops it. Default 4.0.
    pub contrast_scale: f32,
}

impl Default for LabTextureConfig {
    fn default() -> Self {
        Self {
            colour_scales: vec![1.0, 4.0],
            texture_scales: vec![1.0, 2.0, 4.0],
            energy_window: 2.0,
            contrast_scale: 4.0,
        }
    }
}

#[typetag::serde(name = "lab_texture")]
impl ExtractorConfig for LabTextureConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn FeatureExtractor>, ConfigError> {
        let check =
            |key: &str, values: &[f32]| match values.iter().find(|s| !(s.is_finite() && **s > 0.0 && **s <= 64.0)) {
                Some(bad) => Err(ConfigError::invalid(key, format!("scales must be in (0, 64] pixels, found {bad}"))),
                None => Ok(()),
            };
        check("colour_scales", &self.colour_scales)?;
        check("texture_scales", &self.texture_scales)?;
        check("energy_window", &[self.energy_window])?;
        if !(self.contrast_scale.is_finite() && (0.0..=64.0).contains(&self.contrast_scale)) {
            return Err(ConfigError::invalid(
                "contrast_scale",
                format!("must be in [0, 64] pixels, found {}", self.contrast_scale),
            ));
        }
        let extractor = LabTexture { config: self.clone() };
        if extractor.channels() == 0 {
            return Err(ConfigError::invalid(
                "colour_scales",
                "the descriptor has no channels: give at least one scale",
            ));
        }
        Ok(Box::new(extractor))
    }
}

imost_core::register_plugin!(
    Extractor,
    "lab_texture",
    "embedded CIELAB + oriented gradient energy + local contrast descriptor, no model file"
);

/// The embedded colour + texture descriptor.
#[derive(Debug, Clone)]
pub struct LabTexture {
    config: LabTextureConfig,
}

impl LabTexture {
    pub fn new(config: LabTextureConfig) -> Self {
        Self { config }
    }
}

// Fixed normalisations (not per image, so scenes stay comparable): L*, a*, b* to
// about unit range; energies compressed by log(1 + e / ENERGY_UNIT).
const LAB_UNIT: f32 = 50.0;
const ENERGY_UNIT: f32 = 2.0;
const CONTRAST_UNIT: f32 = 20.0;

impl FeatureExtractor for LabTexture {
    fn channels(&self) -> usize {
        3 * self.config.colour_scales.len()
            + 4 * self.config.texture_scales.len()
            + usize::from(self.config.contrast_scale > 0.0)
    }

    fn extract(&self, image: &RgbImage) -> Result<FeatureMap> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let lab = rgb_to_lab(image);
        let mut channels: Vec<Vec<f32>> = Vec::with_capacity(self.channels());
        for &sigma in &self.config.colour_scales {
            for (c, plane) in lab.iter().enumerate() {
                let offset = if c == 0 { LAB_UNIT } else { 0.0 };
                let mut smooth = gaussian(plane, width, height, sigma);
                smooth.iter_mut().for_each(|v| *v = (*v - offset) / LAB_UNIT);
                channels.push(smooth);
            }
        }
        let lightness = &lab[0];
        for &sigma in &self.config.texture_scales {
            let smooth = gaussian(lightness, width, height, sigma);
            let (gx, gy) = gradients(&smooth, width, height);
            // Scale-normalised (σ·∇) so a pattern gives similar energy at its own scale.
            let energies: [Vec<f32>; 4] = [
                gx.iter().map(|g| (g * sigma).abs()).collect(),
                gy.iter().map(|g| (g * sigma).abs()).collect(),
                gx.iter().zip(&gy).map(|(x, y)| ((x + y) * sigma).abs() * std::f32::consts::FRAC_1_SQRT_2).collect(),
                gx.iter().zip(&gy).map(|(x, y)| ((x - y) * sigma).abs() * std::f32::consts::FRAC_1_SQRT_2).collect(),
            ];
            for energy in energies {
                let mut pooled = gaussian(&energy, width, height, sigma * self.config.energy_window);
                pooled.iter_mut().for_each(|v| *v = (*v / ENERGY_UNIT).ln_1p());
                channels.push(pooled);
            }
        }
        if self.config.contrast_scale > 0.0 {
            let sigma = self.config.contrast_scale;
            let mean = gaussian(lightness, width, height, sigma);
            let squares: Vec<f32> = lightness.iter().map(|v| v * v).collect();
            let mean_sq = gaussian(&squares, width, height, sigma);
            channels
                .push(mean.iter().zip(&mean_sq).map(|(m, s)| (s - m * m).max(0.0).sqrt() / CONTRAST_UNIT).collect());
        }
        FeatureMap::new(channels.len(), height, width, channels.concat())
    }
}

/// Central differences, one-sided at the border.
fn gradients(plane: &[f32], width: usize, height: usize) -> (Vec<f32>, Vec<f32>) {
    let mut gx = vec![0.0; plane.len()];
    let mut gy = vec![0.0; plane.len()];
    for y in 0..height {
        for x in 0..width {
            let (xl, xr) = (x.saturating_sub(1), (x + 1).min(width - 1));
            let (yu, yd) = (y.saturating_sub(1), (y + 1).min(height - 1));
            let i = y * width + x;
            gx[i] = (plane[y * width + xr] - plane[y * width + xl]) / (xr - xl).max(1) as f32;
            gy[i] = (plane[yd * width + x] - plane[yu * width + x]) / (yd - yu).max(1) as f32;
        }
    }
    (gx, gy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::image::Rgb;

    fn extractor() -> LabTexture {
        LabTexture::new(LabTextureConfig::default())
    }

    #[test]
    fn shape_and_channel_count() {
        let map = extractor().extract(&RgbImage::from_pixel(20, 10, Rgb([90, 120, 40]))).unwrap();
        assert_eq!((map.channels(), map.height(), map.width()), (19, 10, 20));
        map.check_finite().unwrap();
        // A flat image has no texture energy and no contrast.
        for c in 6..19 {
            assert!(map.channel(c).iter().all(|v| v.abs() < 1e-4), "channel {c}");
        }
    }

    #[test]
    fn stripes_excite_the_orientation_across_them() {
        // Vertical stripes (varying along x) of period 4 px.
        let stripes = RgbImage::from_fn(32, 32, |x, _| if (x / 2) % 2 == 0 { Rgb([200; 3]) } else { Rgb([50; 3]) });
        let map = extractor().extract(&stripes).unwrap();
        let centre = 16 * 32 + 16;
        // Scale σ=1: channel 6 is |∂x|, 7 is |∂y|.
        let (ex, ey) = (map.channel(6)[centre], map.channel(7)[centre]);
        assert!(ex > 0.5 && ey < 0.05 * ex, "∂x energy {ex}, ∂y energy {ey}");
    }

    #[test]
    fn colour_separates_green_from_grey() {
        let green = extractor().extract(&RgbImage::from_pixel(8, 8, Rgb([40, 160, 40]))).unwrap();
        let grey = extractor().extract(&RgbImage::from_pixel(8, 8, Rgb([120, 120, 120]))).unwrap();
        // a* is strongly negative for green, about zero for grey.
        assert!(green.channel(1)[0] < -0.5 && grey.channel(1)[0].abs() < 0.01);
    }

    #[test]
    fn bad_scales_are_config_errors_naming_the_key() {
        let ctx = BuildContext { seed: 0, feature_channels: 0 };
        let config = LabTextureConfig { texture_scales: vec![1.0, -2.0], ..Default::default() };
        assert_eq!(config.build(&ctx).err().map(|e| e.key), Some("texture_scales".into()));
    }
}

//! `lab_texture`: the embedded dense descriptor, no model file needed. Per pixel:
//! CIELAB smoothed at a few scales, oriented gradient energies of L* at a few scales
//! (a steerable first-derivative filter bank), and the local contrast of L*.

use imost_core::config::{BuildContext, ExtractorConfig};
use imost_core::{ConfigError, FeatureExtractor, FeatureMap, Result, RgbImage};

use rayon::prelude::*;

use imost_imaging::blur::{gaussian, gaussian_into};
use imost_imaging::lab::rgb_to_lab;

/// `kind = "lab_texture"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabTextureConfig {
    /// σ (pixels) at which L*, a*, b* are smoothed, three channels each. Default
    /// [3.0, 8.0]: the colour of a pixel's patch and of its neighbourhood. Like the
    /// paper's ViT features (one per 8×8 patch), a descriptor of the patch, not the
    /// pixel: grout lines and plank seams do not read as another surface. On the
    /// five-scene walk these and the texture scales below gave 0.907 / 0.916 average
    /// final IoU (seeds 0, 1) against 0.891 / 0.885 at [1, 4] and [1, 2, 4].
    pub colour_scales: Vec<f32>,
    /// σ (pixels) of the derivative filters, four orientation channels each. Default
    /// [2.0, 4.0, 8.0]: fine grain to coarse pattern, an octave apart.
    pub texture_scales: Vec<f32>,
    /// Energies are averaged over σ = `energy_window` × the filter's σ. Default 2.0.
    pub energy_window: f32,
    /// σ (pixels) of the window of the local L* contrast channel; 0 drops it. Default 8.0.
    pub contrast_scale: f32,
    /// Append, for every channel above, its mean over the whole image: the same for every
    /// pixel of a frame, a summary of the scene it sits in, so that one learner can call
    /// a surface ground in one scene and not in another (docs/experiments/036). Default
    /// false.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub image_context: bool,
}

impl Default for LabTextureConfig {
    fn default() -> Self {
        Self {
            colour_scales: vec![3.0, 8.0],
            texture_scales: vec![2.0, 4.0, 8.0],
            energy_window: 2.0,
            contrast_scale: 8.0,
            image_context: false,
        }
    }
}

#[imost_core::plugin(
    "lab_texture",
    "embedded CIELAB + oriented gradient energy + local contrast descriptor, no model file"
)]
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

impl LabTexture {
    /// The descriptor's groups of channels, in the map's channel order.
    fn groups(&self) -> Vec<Group> {
        let config = &self.config;
        let mut groups: Vec<Group> = config.colour_scales.iter().map(|&s| Group::Colour(s)).collect();
        groups.extend(config.texture_scales.iter().map(|&s| Group::Texture(s)));
        if config.contrast_scale > 0.0 {
            groups.push(Group::Contrast(config.contrast_scale));
        }
        groups
    }
}

impl FeatureExtractor for LabTexture {
    fn channels(&self) -> usize {
        let own: usize = self.groups().into_iter().map(Group::channels).sum();
        if self.config.image_context { 2 * own } else { own }
    }

    fn extract(&self, image: &RgbImage) -> Result<FeatureMap> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let lab = rgb_to_lab(image);
        let config = &self.config;
        let groups = self.groups();
        // The groups are independent, so they run in parallel, each into its own
        // channels of the map: the output order is the groups' order whatever the
        // scheduling.
        let pixels = width * height;
        let own: usize = groups.iter().map(|g| g.channels()).sum();
        let mut data = vec![0.0f32; own * pixels];
        if pixels == 0 {
            // Nothing to smooth (and no plane to split the map into).
            return FeatureMap::new(self.channels(), height, width, Vec::new());
        }
        let mut outputs = Vec::with_capacity(groups.len());
        let mut rest = data.as_mut_slice();
        for group in &groups {
            let (head, tail) = rest.split_at_mut(group.channels() * pixels);
            outputs.push(head);
            rest = tail;
        }
        groups
            .par_iter()
            .zip(outputs)
            .for_each(|(group, out)| group.write(&lab, width, height, config.energy_window, out));
        let map = FeatureMap::new(own, height, width, data)?;
        Ok(if config.image_context { map.with_constant_channels(&map.channel_means()) } else { map })
    }
}

/// One scale's channels of the descriptor.
#[derive(Debug, Clone, Copy)]
enum Group {
    /// L*, a*, b* smoothed at σ.
    Colour(f32),
    /// Four oriented gradient energies of L* at σ.
    Texture(f32),
    /// The local standard deviation of L* over a window of σ.
    Contrast(f32),
}

impl Group {
    fn channels(self) -> usize {
        match self {
            Group::Colour(_) => 3,
            Group::Texture(_) => 4,
            Group::Contrast(_) => 1,
        }
    }

    /// The group's channels into `out`, one plane of `width × height` after another.
    fn write(self, lab: &[Vec<f32>; 3], width: usize, height: usize, energy_window: f32, out: &mut [f32]) {
        let pixels = width * height;
        match self {
            Group::Colour(sigma) => {
                for (c, (plane, smooth)) in lab.iter().zip(out.chunks_exact_mut(pixels)).enumerate() {
                    let offset = if c == 0 { LAB_UNIT } else { 0.0 };
                    gaussian_into(plane, width, height, sigma, smooth);
                    smooth.iter_mut().for_each(|v| *v = (*v - offset) / LAB_UNIT);
                }
            }
            Group::Texture(sigma) => {
                let smooth = gaussian(&lab[0], width, height, sigma);
                let (gx, gy) = gradients(&smooth, width, height);
                // Scale-normalised (σ·∇) so a pattern gives similar energy at its own scale.
                let diagonal = sigma * std::f32::consts::FRAC_1_SQRT_2;
                let energies: [Vec<f32>; 4] = [
                    gx.iter().map(|g| (g * sigma).abs()).collect(),
                    gy.iter().map(|g| (g * sigma).abs()).collect(),
                    gx.iter().zip(&gy).map(|(x, y)| ((x + y) * diagonal).abs()).collect(),
                    gx.iter().zip(&gy).map(|(x, y)| ((x - y) * diagonal).abs()).collect(),
                ];
                for (energy, pooled) in energies.iter().zip(out.chunks_exact_mut(pixels)) {
                    gaussian_into(energy, width, height, sigma * energy_window, pooled);
                    pooled.iter_mut().for_each(|v| *v = compress(*v / ENERGY_UNIT));
                }
            }
            Group::Contrast(sigma) => {
                // Variance is shift-invariant; centring on the image's mean keeps
                // E[L²] − E[L]² from cancelling catastrophically in f32 on flat ground.
                let centre = lab[0].iter().map(|&v| f64::from(v)).sum::<f64>() / lab[0].len().max(1) as f64;
                let lightness: Vec<f32> = lab[0].iter().map(|&v| v - centre as f32).collect();
                let mean = gaussian(&lightness, width, height, sigma);
                let squares: Vec<f32> = lightness.iter().map(|v| v * v).collect();
                let mean_sq = gaussian(&squares, width, height, sigma);
                for ((o, m), s) in out.iter_mut().zip(&mean).zip(&mean_sq) {
                    *o = (s - m * m).max(0.0).sqrt() / CONTRAST_UNIT;
                }
            }
        }
    }
}

/// Compresses an energy's dynamic range: ln(1 + x). Written with `ln`, which is cheaper
/// than `ln_1p` (11.8 → 9.8 ms per 224² frame); x ≥ 0, so `ln_1p`'s precision near 0
/// does not matter here.
fn compress(x: f32) -> f32 {
    (1.0 + x).ln()
}

/// Central differences, one-sided at the border; whole-row slices, so it vectorises.
fn gradients(plane: &[f32], width: usize, height: usize) -> (Vec<f32>, Vec<f32>) {
    let mut gx = vec![0.0; plane.len()];
    let mut gy = vec![0.0; plane.len()];
    if width >= 2 {
        for (row, out) in plane.chunks_exact(width).zip(gx.chunks_exact_mut(width)) {
            for ((o, &r), &l) in out[1..width - 1].iter_mut().zip(&row[2..]).zip(row) {
                *o = 0.5 * (r - l);
            }
            out[0] = row[1] - row[0];
            out[width - 1] = row[width - 1] - row[width - 2];
        }
    }
    if height >= 2 {
        let row = |y: usize| &plane[y * width..(y + 1) * width];
        for y in 0..height {
            let (up, down, scale) = match y {
                0 => (0, 1, 1.0),
                y if y == height - 1 => (y - 1, y, 1.0),
                y => (y - 1, y + 1, 0.5),
            };
            for ((o, &d), &u) in gy[y * width..(y + 1) * width].iter_mut().zip(row(down)).zip(row(up)) {
                *o = scale * (d - u);
            }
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
    fn an_empty_image_gives_an_empty_map() {
        for (w, h) in [(0, 10), (20, 0)] {
            let map = extractor().extract(&RgbImage::new(w, h)).unwrap();
            assert_eq!((map.channels(), map.height(), map.width()), (19, h as usize, w as usize));
        }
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
    fn the_image_context_is_each_channel_s_mean_on_every_pixel() {
        let image = RgbImage::from_fn(24, 16, |x, y| Rgb([(x * 10) as u8, (y * 15) as u8, 60]));
        let plain = extractor().extract(&image).unwrap();
        let with = LabTexture::new(LabTextureConfig { image_context: true, ..Default::default() });
        assert_eq!(with.channels(), 38);
        let map = with.extract(&image).unwrap();
        assert_eq!((map.channels(), map.height(), map.width()), (38, 16, 24));
        for c in 0..19 {
            assert_eq!(map.channel(c), plain.channel(c), "the descriptor's own channels are unchanged: {c}");
            let mean = plain.channel(c).iter().map(|&v| f64::from(v)).sum::<f64>() / (24.0 * 16.0);
            assert!(map.channel(19 + c).iter().all(|&v| (f64::from(v) - mean).abs() < 1e-5), "channel {c}");
        }
        // The key stays out of a config that does not set it, so resolved configs and
        // the runs they name are unchanged.
        let text = toml::to_string(&LabTextureConfig::default()).unwrap();
        assert!(!text.contains("image_context"), "{text}");
    }

    #[test]
    fn gradients_of_a_ramp_are_its_slopes_everywhere() {
        let (w, h) = (7, 5);
        let ramp: Vec<f32> = (0..w * h).map(|i| 2.0 * (i % w) as f32 + 3.0 * (i / w) as f32).collect();
        let (gx, gy) = gradients(&ramp, w, h);
        assert!(gx.iter().all(|g| (g - 2.0).abs() < 1e-6), "{gx:?}");
        assert!(gy.iter().all(|g| (g - 3.0).abs() < 1e-6), "{gy:?}");
    }

    #[test]
    fn stripes_excite_the_orientation_across_them() {
        // Vertical stripes (varying along x) of period 4 px.
        let stripes = RgbImage::from_fn(32, 32, |x, _| if (x / 2) % 2 == 0 { Rgb([200; 3]) } else { Rgb([50; 3]) });
        let fine = LabTextureConfig { texture_scales: vec![1.0, 2.0, 4.0], ..Default::default() };
        let map = LabTexture::new(fine).extract(&stripes).unwrap();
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

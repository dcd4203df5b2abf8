//! The working resolution (issue 20): the size the extractor, annotator, learner and
//! refiner see, whatever size the camera streams.
//!
//! Their scales are in pixels (the descriptor's windows, the segmenter's scales, the
//! refiner's segments), chosen at 320×240. An image wider than the working width is
//! downscaled to it before any of them sees it, and every map is brought back to the
//! input's size, so metrics, overlays and callers get full-resolution predictions.

/// The narrowest working width: below it the descriptor's windows cover the image.
pub const MIN_WORKING_WIDTH: u32 = 16;

/// The width the components work at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "WidthValue", into = "WidthValue")]
pub enum WorkingWidth {
    /// Each image at its own size (`"input"`).
    Input,
    /// Images wider than this many pixels are downscaled to it.
    Pixels(u32),
}

/// The TOML form of [`WorkingWidth`]: a number of pixels or `"input"`.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
enum WidthValue {
    Pixels(i64),
    Name(String),
}

impl TryFrom<WidthValue> for WorkingWidth {
    type Error = String;

    fn try_from(value: WidthValue) -> Result<Self, String> {
        match value {
            WidthValue::Name(name) if name == "input" => Ok(Self::Input),
            WidthValue::Name(name) => Err(format!("expected a width in pixels or \"input\", found \"{name}\"")),
            WidthValue::Pixels(pixels) => match u32::try_from(pixels) {
                Ok(pixels) if pixels >= MIN_WORKING_WIDTH => Ok(Self::Pixels(pixels)),
                _ => Err(format!("must be at least {MIN_WORKING_WIDTH} pixels (or \"input\"), found {pixels}")),
            },
        }
    }
}

impl From<WorkingWidth> for WidthValue {
    fn from(width: WorkingWidth) -> Self {
        match width {
            WorkingWidth::Input => Self::Name("input".to_owned()),
            WorkingWidth::Pixels(pixels) => Self::Pixels(i64::from(pixels)),
        }
    }
}

/// How an image is brought down to the working width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Downscale {
    /// Each working pixel the mean of the input pixels it covers, as a camera of the
    /// working size would integrate its pixel's area.
    #[default]
    Area,
    /// A triangle kernel widened by the ratio (image's `Triangle`): smoother than the
    /// area, each working pixel reaching half a pixel into its neighbours.
    Triangle,
    /// The input pixel under each working pixel's centre: no averaging, the texture's
    /// contrast kept as a one-sample-per-pixel render of the working size has it.
    Nearest,
}

/// Which image the features are extracted from when the working size is not the input's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExtractAt {
    /// The working image, like every other component.
    #[default]
    Working,
    /// The input image, each feature channel then area-pooled to the working size: a
    /// texture finer than a working pixel still shows in the features (its filters'
    /// energies are averaged, not the pixels they respond to), at the input's extraction
    /// cost.
    Input,
}

/// The `[resolution]` table of a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResolutionConfig {
    /// Default `"input"`: every image at its own size. 320, the width every pixel scale
    /// of the shipped variants was chosen at, works a 640×480 camera 4–5× faster but,
    /// measured on the five-scene walk, learns less (docs/experiments/011): a choice
    /// of speed over quality the user makes.
    pub working_width: WorkingWidth,
    /// Default `area`.
    pub downscale: Downscale,
    /// Default `working`.
    pub extract_at: ExtractAt,
}

impl Default for ResolutionConfig {
    fn default() -> Self {
        Self { working_width: WorkingWidth::Input, downscale: Downscale::Area, extract_at: ExtractAt::Working }
    }
}

impl ResolutionConfig {
    /// The size an image of `width`×`height` is worked at: its own when it is no wider
    /// than the working width, else the working width and the height that keeps the
    /// image's aspect (rounded, at least one row).
    pub fn working_size(&self, width: u32, height: u32) -> (u32, u32) {
        match self.working_width {
            WorkingWidth::Pixels(working) if width > working => {
                let rows = (f64::from(height) * f64::from(working) / f64::from(width)).round();
                (working, (rows as u32).max(1))
            }
            _ => (width, height),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wider_images_keep_their_aspect_and_narrower_ones_their_size() {
        let config = ResolutionConfig { working_width: WorkingWidth::Pixels(320), ..Default::default() };
        assert_eq!(config.working_size(640, 480), (320, 240));
        assert_eq!(config.working_size(1280, 960), (320, 240));
        assert_eq!(config.working_size(1920, 1080), (320, 180));
        assert_eq!(config.working_size(320, 240), (320, 240));
        assert_eq!(config.working_size(96, 72), (96, 72));
        assert_eq!(config.working_size(100_000, 1), (320, 1));
        let input = ResolutionConfig::default();
        assert_eq!(input.working_size(1280, 960), (1280, 960));
    }
}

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
            WidthValue::Pixels(pixels) => width_in_pixels(pixels, "input").map(Self::Pixels),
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

/// A width of at least [`MIN_WORKING_WIDTH`] pixels; `named` is the other value the key takes.
fn width_in_pixels(pixels: i64, named: &str) -> Result<u32, String> {
    match u32::try_from(pixels) {
        Ok(pixels) if pixels >= MIN_WORKING_WIDTH => Ok(pixels),
        _ => Err(format!("must be at least {MIN_WORKING_WIDTH} pixels (or \"{named}\"), found {pixels}")),
    }
}

/// The width the annotator works at, no wider than the working width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "WidthValue", into = "WidthValue")]
pub enum AnnotateWidth {
    /// The working size, as every other component (`"working"`).
    #[default]
    Working,
    /// Working images wider than this many pixels are annotated downscaled to it (area),
    /// the mask brought back to the working size (nearest).
    Pixels(u32),
}

impl TryFrom<WidthValue> for AnnotateWidth {
    type Error = String;

    fn try_from(value: WidthValue) -> Result<Self, String> {
        match value {
            WidthValue::Name(name) if name == "working" => Ok(Self::Working),
            WidthValue::Name(name) => Err(format!("expected a width in pixels or \"working\", found \"{name}\"")),
            WidthValue::Pixels(pixels) => width_in_pixels(pixels, "working").map(Self::Pixels),
        }
    }
}

impl From<AnnotateWidth> for WidthValue {
    fn from(width: AnnotateWidth) -> Self {
        match width {
            AnnotateWidth::Working => Self::Name("working".to_owned()),
            AnnotateWidth::Pixels(pixels) => Self::Pixels(i64::from(pixels)),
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
    /// Both: the working image's features, then the input's pooled to the working size
    /// (twice the extractor's channels): the working image's edges and the input's finer
    /// texture side by side, the learner weighing them. An image no wider than the
    /// working width has its features twice, so the channels never depend on the input.
    Both,
}

/// The `[resolution]` table of a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResolutionConfig {
    /// Default `"input"`: every image at its own size. 320, the width every pixel scale
    /// of the shipped variants was chosen at, works a 640×480 camera 4–5× faster but,
    /// measured on the five-scene walk, learns less (docs/experiments/011): a choice
    /// of speed over quality the user makes. The shipped `imost-embedded.toml` sets 640
    /// with nearest sampling, chosen at 1280×960 (docs/experiments/039).
    pub working_width: WorkingWidth,
    /// Default `area`; `nearest` keeps one camera pixel per working pixel, the per-pixel
    /// noise and grain the pixel scales were chosen on (039).
    pub downscale: Downscale,
    /// Default `working`.
    pub extract_at: ExtractAt,
    /// Default `"working"`: the annotator sees the working image. A smaller width
    /// annotates it downscaled: the annotator is the loop's dearest stage at a camera's
    /// size, while the features and the learner keep the working size's detail.
    pub annotate_width: AnnotateWidth,
}

impl Default for ResolutionConfig {
    fn default() -> Self {
        Self {
            working_width: WorkingWidth::Input,
            downscale: Downscale::Area,
            extract_at: ExtractAt::Working,
            annotate_width: AnnotateWidth::Working,
        }
    }
}

impl ResolutionConfig {
    /// The channels of the features the components see, for an extractor of
    /// `extractor_channels`: twice them for [`ExtractAt::Both`].
    pub fn feature_channels(&self, extractor_channels: usize) -> usize {
        match self.extract_at {
            ExtractAt::Both => 2 * extractor_channels,
            ExtractAt::Working | ExtractAt::Input => extractor_channels,
        }
    }

    /// The size an image of `width`×`height` is worked at: its own when it is no wider
    /// than the working width, else the working width and the height that keeps the
    /// image's aspect (rounded, at least one row).
    pub fn working_size(&self, width: u32, height: u32) -> (u32, u32) {
        match self.working_width {
            WorkingWidth::Pixels(working) => narrowed(width, height, working),
            WorkingWidth::Input => (width, height),
        }
    }

    /// The size a working image of `width`×`height` is annotated at, by the same rule.
    pub fn annotating_size(&self, width: u32, height: u32) -> (u32, u32) {
        match self.annotate_width {
            AnnotateWidth::Pixels(annotating) => narrowed(width, height, annotating),
            AnnotateWidth::Working => (width, height),
        }
    }
}

/// `width`×`height` at most `at_most` wide, its aspect kept (rows rounded, at least one).
fn narrowed(width: u32, height: u32, at_most: u32) -> (u32, u32) {
    if width <= at_most {
        return (width, height);
    }
    let rows = (f64::from(height) * f64::from(at_most) / f64::from(width)).round();
    (at_most, (rows as u32).max(1))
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
        assert_eq!(input.annotating_size(1280, 960), (1280, 960));
        let annotating = ResolutionConfig { annotate_width: AnnotateWidth::Pixels(320), ..input };
        assert_eq!(annotating.annotating_size(640, 480), (320, 240));
        assert_eq!(annotating.annotating_size(320, 240), (320, 240));
    }

    #[test]
    fn widths_read_from_toml_name_their_other_value() {
        let read = |text: &str| toml::from_str::<ResolutionConfig>(text).map_err(|e| e.to_string());
        assert_eq!(read("annotate_width = 320").unwrap().annotate_width, AnnotateWidth::Pixels(320));
        assert_eq!(read("annotate_width = \"working\"").unwrap().annotate_width, AnnotateWidth::Working);
        let error = read("annotate_width = \"input\"").unwrap_err();
        assert!(error.contains("\"working\""), "{error}");
        let error = read("annotate_width = 4").unwrap_err();
        assert!(error.contains("at least 16"), "{error}");
        let error = read("working_width = 4").unwrap_err();
        assert!(error.contains("\"input\""), "{error}");
    }
}

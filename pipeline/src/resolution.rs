//! One image's two sizes, the input's and the working one (`imost_core::resolution`):
//! images, cameras and masks go down to the working size, maps come back up.

use std::borrow::Cow;

use image::imageops::FilterType;
use imost_core::geometry::PinholeCamera;
use imost_core::resolution::{Downscale, ExtractAt, ResolutionConfig};
use imost_core::{FeatureExtractor, FeatureMap, Mask, Result, RgbImage, ScoreMap};
use imost_imaging::resize::{area_image, area_plane, resize_plane};

/// The input's size and the size the components work at, (width, height) each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Sizes {
    pub(crate) input: (u32, u32),
    pub(crate) working: (u32, u32),
    /// The size the annotator sees, no larger than the working one.
    pub(crate) annotating: (u32, u32),
    downscale: Downscale,
    extract_at: ExtractAt,
}

impl Sizes {
    pub(crate) fn of(config: &ResolutionConfig, width: u32, height: u32) -> Self {
        let working = config.working_size(width, height);
        Self {
            input: (width, height),
            working,
            annotating: config.annotating_size(working.0, working.1),
            downscale: config.downscale,
            extract_at: config.extract_at,
        }
    }

    /// The sizes of an image of a mask's size.
    pub(crate) fn of_mask(config: &ResolutionConfig, mask: &Mask) -> Self {
        Self::of(config, mask.width() as u32, mask.height() as u32)
    }

    fn resampled(&self) -> bool {
        self.input != self.working
    }

    /// `image` at the working size, by the configured [`Downscale`].
    pub(crate) fn image<'a>(&self, image: &'a RgbImage) -> Cow<'a, RgbImage> {
        if !self.resampled() {
            return Cow::Borrowed(image);
        }
        Cow::Owned(self.downscaled(image, self.working))
    }

    fn downscaled(&self, image: &RgbImage, (width, height): (u32, u32)) -> RgbImage {
        match self.downscale {
            Downscale::Area => area_image(image, width, height),
            Downscale::Triangle => image::imageops::resize(image, width, height, FilterType::Triangle),
            Downscale::Nearest => image::imageops::resize(image, width, height, FilterType::Nearest),
        }
    }

    /// Whether the annotator sees a smaller image than the working one.
    pub(crate) fn annotates_smaller(&self) -> bool {
        self.annotating != self.working
    }

    /// A `working` image at the annotator's size, by the configured [`Downscale`].
    pub(crate) fn annotator_image<'a>(&self, working: &'a RgbImage) -> Cow<'a, RgbImage> {
        if !self.annotates_smaller() {
            return Cow::Borrowed(working);
        }
        Cow::Owned(self.downscaled(working, self.annotating))
    }

    /// Working-size `features` at the annotator's size, each channel area-pooled.
    pub(crate) fn annotator_features<'a>(&self, features: &'a FeatureMap) -> Result<Cow<'a, FeatureMap>> {
        if !self.annotates_smaller() {
            return Ok(Cow::Borrowed(features));
        }
        Ok(Cow::Owned(pooled(features, self.annotating)?))
    }

    /// The camera that took the image the annotator sees.
    pub(crate) fn annotator_camera(&self, camera: &PinholeCamera) -> PinholeCamera {
        if self.annotating == self.input {
            return *camera;
        }
        camera.resized(self.annotating.0, self.annotating.1)
    }

    /// An input-size `mask` at the annotator's size, each pixel the label under its centre.
    pub(crate) fn mask_to_annotator(&self, mask: &Mask) -> Result<Mask> {
        nearest(mask, self.annotating)
    }

    /// An annotator-size `mask` at the working size, each pixel the label under its centre.
    pub(crate) fn mask_from_annotator(&self, mask: Mask) -> Result<Mask> {
        if !self.annotates_smaller() {
            return Ok(mask);
        }
        nearest(&mask, self.working)
    }

    /// A point of the annotator's image in the working image's pixels.
    pub(crate) fn point_from_annotator(&self, (x, y): (f64, f64)) -> (f64, f64) {
        let scale = |to: u32, from: u32| f64::from(to) / f64::from(from);
        (x * scale(self.working.0, self.annotating.0), y * scale(self.working.1, self.annotating.1))
    }

    /// The features at the working size of the frame whose input image is `input` and
    /// working image `working`: extracted from `working`; or from `input`, each channel
    /// area-pooled to the working size ([`ExtractAt::Input`]); or both, the working
    /// image's channels first ([`ExtractAt::Both`]).
    pub(crate) fn features(
        &self,
        extractor: &dyn FeatureExtractor,
        input: &RgbImage,
        working: &RgbImage,
    ) -> Result<FeatureMap> {
        match self.extract_at {
            ExtractAt::Working => extractor.extract(working),
            ExtractAt::Input if self.resampled() => self.pooled(extractor, input),
            ExtractAt::Input => extractor.extract(working),
            ExtractAt::Both => {
                let own = extractor.extract(working)?;
                let pooled = self.resampled().then(|| self.pooled(extractor, input)).transpose()?;
                let second = pooled.as_ref().unwrap_or(&own);
                let data = [own.data(), second.data()].concat();
                FeatureMap::new(own.channels() + second.channels(), own.height(), own.width(), data)
            }
        }
    }

    /// The features of `input`, each channel area-pooled to the working size.
    fn pooled(&self, extractor: &dyn FeatureExtractor, input: &RgbImage) -> Result<FeatureMap> {
        pooled(&extractor.extract(input)?, self.working)
    }

    /// A working-size `mask` at the input's size, each pixel the label under its centre.
    pub(crate) fn mask_to_input(&self, mask: &Mask) -> Result<Mask> {
        nearest(mask, self.input)
    }

    /// A working-size `map` at the input's size, bilinear with half-pixel centres.
    pub(crate) fn map_to_input(&self, map: ScoreMap) -> Result<ScoreMap> {
        let (width, height) = (self.input.0 as usize, self.input.1 as usize);
        if map.width() == width && map.height() == height {
            return Ok(map);
        }
        ScoreMap::new(width, height, resize_plane(map.values(), map.width(), map.height(), width, height))
    }
}

/// `full` at `(width, height)`, each channel the area mean of the pixels it covers (a
/// box mean for a whole ratio).
fn pooled(full: &FeatureMap, (width, height): (u32, u32)) -> Result<FeatureMap> {
    let (width, height) = (width as usize, height as usize);
    let mut pooled = Vec::with_capacity(full.channels() * width * height);
    let factors = box_factors((full.width(), full.height()), (width, height));
    for channel in 0..full.channels() {
        let plane = full.channel(channel);
        match factors {
            Some(factors) => box_mean(plane, full.width(), factors, (width, height), &mut pooled),
            None => pooled.extend(area_plane(plane, full.width(), full.height(), width, height)),
        }
    }
    FeatureMap::new(full.channels(), height, width, pooled)
}

/// The whole factors by which `input` shrinks to `output` on each side, if both are whole.
fn box_factors(input: (usize, usize), output: (usize, usize)) -> Option<(usize, usize)> {
    (input.0.is_multiple_of(output.0) && input.1.is_multiple_of(output.1))
        .then(|| (input.0 / output.0, input.1 / output.1))
}

/// The area mean of `plane` (`width` wide) over blocks of `fx`×`fy` pixels, appended to
/// `out`: what [`area_plane`] computes for a whole ratio, in one pass over the rows.
fn box_mean(plane: &[f32], width: usize, (fx, fy): (usize, usize), (out_w, out_h): (usize, usize), out: &mut Vec<f32>) {
    let scale = 1.0 / (fx * fy) as f32;
    let mut row = vec![0.0f32; out_w];
    for y in 0..out_h {
        row.fill(0.0);
        for line in plane[y * fy * width..(y + 1) * fy * width].chunks_exact(width) {
            for (sum, block) in row.iter_mut().zip(line.chunks_exact(fx)) {
                *sum += block.iter().sum::<f32>();
            }
        }
        out.extend(row.iter().map(|sum| sum * scale));
    }
}

/// `mask` at `(width, height)`, each pixel the source label under its centre.
fn nearest(mask: &Mask, (width, height): (u32, u32)) -> Result<Mask> {
    let (width, height) = (width as usize, height as usize);
    if mask.width() == width && mask.height() == height {
        return Ok(mask.clone());
    }
    let source = |out: usize, to: usize, from: usize| ((out * 2 + 1) * from / (to * 2)).min(from - 1);
    let columns: Vec<usize> = (0..width).map(|x| source(x, width, mask.width())).collect();
    let mut labels = Vec::with_capacity(width * height);
    for y in 0..height {
        let row = source(y, height, mask.height());
        labels.extend(columns.iter().map(|&x| mask.get(x, row)));
    }
    Mask::new(width, height, labels)
}

#[cfg(test)]
mod tests {
    use imost_core::Label;
    use imost_core::resolution::WorkingWidth;

    use super::*;

    #[test]
    fn an_image_no_wider_than_the_working_width_is_left_as_it_is() {
        let config = ResolutionConfig { working_width: WorkingWidth::Pixels(320), ..Default::default() };
        let sizes = Sizes::of(&config, 320, 240);
        let image = RgbImage::from_fn(320, 240, |x, y| image::Rgb([x as u8, y as u8, 7]));
        assert!(matches!(sizes.image(&image), Cow::Borrowed(_)));
        let map = ScoreMap::new(320, 240, vec![0.25; 320 * 240]).unwrap();
        assert_eq!(sizes.map_to_input(map.clone()).unwrap().values(), map.values());
    }

    /// One feature: how far each pixel's red differs from its right neighbour's, a
    /// texture filter at the finest scale.
    struct Edges;

    impl FeatureExtractor for Edges {
        fn channels(&self) -> usize {
            1
        }

        fn extract(&self, image: &RgbImage) -> Result<FeatureMap> {
            let (w, h) = (image.width(), image.height());
            let red = |x: u32, y: u32| f32::from(image.get_pixel(x.min(w - 1), y).0[0]);
            let data = (0..h).flat_map(|y| (0..w).map(move |x| (red(x + 1, y) - red(x, y)).abs())).collect();
            FeatureMap::new(1, h as usize, w as usize, data)
        }
    }

    #[test]
    fn features_from_the_input_keep_a_texture_finer_than_a_working_pixel_and_come_at_the_working_size() {
        // Stripes one pixel wide: the area downscale to half the width is uniform grey.
        let image = RgbImage::from_fn(8, 4, |x, _| image::Rgb([if x % 2 == 0 { 0 } else { 200 }, 0, 0]));
        let working = ResolutionConfig { working_width: WorkingWidth::Pixels(4), ..Default::default() };
        let sizes = Sizes::of(&working, 8, 4);
        let small = sizes.image(&image);
        let from_working = sizes.features(&Edges, &image, &small).unwrap();
        assert!(from_working.data().iter().all(|&v| v == 0.0), "{:?}", from_working.data());

        let input = ResolutionConfig { extract_at: ExtractAt::Input, ..working };
        let sizes = Sizes::of(&input, 8, 4);
        let from_input = sizes.features(&Edges, &image, &small).unwrap();
        assert_eq!((from_input.width(), from_input.height(), from_input.channels()), (4, 2, 1));
        // Each working pixel the mean of the 2×2 input responses it covers: 200 and 200,
        // except the last column, whose right edge has no neighbour (200 and 0).
        assert_eq!(from_input.data(), [200.0, 200.0, 200.0, 100.0, 200.0, 200.0, 200.0, 100.0]);

        // The whole-ratio pooling is the area mean.
        let plane: Vec<f32> = (0..12 * 6).map(|i| ((i * 37) % 11) as f32 * 0.5).collect();
        let mut boxed = Vec::new();
        box_mean(&plane, 12, (3, 2), (4, 3), &mut boxed);
        for (b, a) in boxed.iter().zip(area_plane(&plane, 12, 6, 4, 3)) {
            assert!((b - a).abs() < 1e-5, "{b} against {a}");
        }

        // An image no wider than the working width is extracted as it is.
        let sizes = Sizes::of(&input, 4, 2);
        assert_eq!(sizes.features(&Edges, &small, &small).unwrap().data(), Edges.extract(&small).unwrap().data());
    }

    #[test]
    fn both_puts_the_working_images_features_before_the_inputs_pooled_ones() {
        let image = RgbImage::from_fn(8, 4, |x, _| image::Rgb([if x % 2 == 0 { 0 } else { 200 }, 0, 0]));
        let both = ResolutionConfig {
            working_width: WorkingWidth::Pixels(4),
            extract_at: ExtractAt::Both,
            ..Default::default()
        };
        assert_eq!(both.feature_channels(Edges.channels()), 2);
        let sizes = Sizes::of(&both, 8, 4);
        let small = sizes.image(&image);
        let features = sizes.features(&Edges, &image, &small).unwrap();
        assert_eq!((features.width(), features.height(), features.channels()), (4, 2, 2));
        assert!(features.channel(0).iter().all(|&v| v == 0.0), "{:?}", features.channel(0));
        assert_eq!(features.channel(1), [200.0, 200.0, 200.0, 100.0, 200.0, 200.0, 200.0, 100.0]);

        // At the working width already: the image's own features, twice.
        let sizes = Sizes::of(&both, 4, 2);
        let features = sizes.features(&Edges, &small, &small).unwrap();
        assert_eq!(features.channels(), 2);
        assert_eq!(features.channel(0), features.channel(1));
        assert_eq!(features.channel(0), Edges.extract(&small).unwrap().data());
    }

    #[test]
    fn the_annotator_sees_the_working_image_pooled_and_its_mask_comes_back_at_the_working_size() {
        use imost_core::resolution::AnnotateWidth;
        let config = ResolutionConfig { annotate_width: AnnotateWidth::Pixels(4), ..Default::default() };
        let sizes = Sizes::of(&config, 8, 4);
        assert_eq!((sizes.working, sizes.annotating), ((8, 4), (4, 2)));
        assert!(sizes.annotates_smaller());
        let image = RgbImage::from_fn(8, 4, |x, _| image::Rgb([if x < 4 { 0 } else { 200 }, 0, 0]));
        assert_eq!(sizes.annotator_image(&image).dimensions(), (4, 2));
        let features = Edges.extract(&image).unwrap();
        let seen = sizes.annotator_features(&features).unwrap();
        assert_eq!((seen.width(), seen.height(), seen.channels()), (4, 2, 1));
        // The edge at x = 3 | 4 lands in the second pooled column: (0 + 200) / 2.
        assert_eq!(seen.data(), [0.0, 100.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0]);

        let camera = PinholeCamera { width: 8, height: 4, fx: 8.0, fy: 8.0, cx: 4.0, cy: 2.0 };
        let small = sizes.annotator_camera(&camera);
        assert_eq!((small.width, small.height, small.fx, small.cx), (4, 2, 4.0, 2.0));
        assert_eq!(sizes.point_from_annotator((1.5, 0.5)), (3.0, 1.0));

        use Label::{NotTraversable as N, Traversable as T};
        let mask = Mask::new(4, 2, vec![T, N, N, N, T, T, N, N]).unwrap();
        let back = sizes.mask_from_annotator(mask).unwrap();
        assert_eq!((back.width(), back.height()), (8, 4));
        assert_eq!(&back.labels()[..8], [T, T, N, N, N, N, N, N]);
        assert_eq!(&back.labels()[24..], [T, T, T, T, N, N, N, N]);

        // By default the annotator sees what every component sees.
        let sizes = Sizes::of(&ResolutionConfig::default(), 8, 4);
        assert!(!sizes.annotates_smaller());
        assert!(matches!(sizes.annotator_image(&image), Cow::Borrowed(_)));
        assert!(matches!(sizes.annotator_features(&features).unwrap(), Cow::Borrowed(_)));
        assert_eq!(sizes.annotator_camera(&camera), camera);
    }

    #[test]
    fn the_default_works_every_image_at_its_own_size() {
        let sizes = Sizes::of(&ResolutionConfig::default(), 1280, 960);
        let image = RgbImage::new(1280, 960);
        assert!(matches!(sizes.image(&image), Cow::Borrowed(_)));
    }

    #[test]
    fn halving_and_doubling_keep_what_each_pixel_covers() {
        let config = ResolutionConfig { working_width: WorkingWidth::Pixels(2), ..Default::default() };
        let sizes = Sizes::of(&config, 4, 2);
        assert_eq!(sizes.working, (2, 1));
        use Label::{NotTraversable as N, Traversable as T};
        let mask = Mask::new(4, 2, vec![T, T, N, N, T, T, N, N]).unwrap();
        let small = sizes.mask_to_annotator(&mask).unwrap();
        assert_eq!(small.labels(), [T, N]);
        assert_eq!(sizes.mask_to_input(&small).unwrap().labels(), mask.labels());
        // Bilinear with half-pixel centres: the two working pixels sit at x = 1 and 3.
        let up = sizes.map_to_input(ScoreMap::new(2, 1, vec![0.0, 1.0]).unwrap()).unwrap();
        assert_eq!(up.values(), [0.0, 0.25, 0.75, 1.0, 0.0, 0.25, 0.75, 1.0]);
        // A uniform image stays uniform through the downscale.
        let image = RgbImage::from_pixel(4, 2, image::Rgb([10, 20, 30]));
        let small = sizes.image(&image);
        assert_eq!(small.dimensions(), (2, 1));
        assert!(small.pixels().all(|p| p.0 == [10, 20, 30]));
    }
}

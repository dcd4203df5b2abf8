//! The working resolution (issue 20): a walk streamed wider than the working width is
//! worked at that width, every map comes back at the input's size, and a full-size
//! prediction is exactly the working-size prediction upsampled.

use imost::core::config::PipelineConfig;
use imost::core::resolution::{AnnotateWidth, Downscale, ResolutionConfig, WorkingWidth};
use imost::imaging::resize::{area_image, resize_plane};
use imost::pipeline::{LivePredictor, RunOptions, run};

use crate::common::{default_config, five_scenes_walk};

/// The shipped config with its `[resolution]` table replaced by `resolution`.
fn default_with(resolution: ResolutionConfig) -> PipelineConfig {
    PipelineConfig { resolution, ..default_config() }
}

fn default_at(working_width: WorkingWidth, downscale: Downscale) -> PipelineConfig {
    default_with(ResolutionConfig { working_width, downscale, ..ResolutionConfig::default() })
}

#[test]
fn a_wide_walk_is_worked_at_the_working_width_and_predicted_at_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let walk = five_scenes_walk(dir.path(), 160, 120, 0.1);
    let halved = default_at(WorkingWidth::Pixels(80), Downscale::Area);
    let native = default_at(WorkingWidth::Input, Downscale::Area);

    let out = dir.path().join("halved");
    let report = run(&halved, &walk, &RunOptions::quiet(&out)).unwrap();
    // Scored on every pixel of the input-sized truth: the maps came back at 160×120.
    let test_frames = walk.test_frames().count() as u64;
    let labelled = report.overall.positives + report.overall.negatives;
    assert!(labelled > test_frames * 80 * 60, "{labelled} labelled pixels in {test_frames} frames");
    let overlay = std::fs::read_dir(out.join("overlays")).unwrap().next().unwrap().unwrap().path();
    let native_overlay = {
        let out = dir.path().join("native");
        let native_report = run(&native, &walk, &RunOptions::quiet(&out)).unwrap();
        assert_eq!(
            (native_report.overall.positives, native_report.overall.negatives),
            (report.overall.positives, report.overall.negatives),
            "both score the same pixels"
        );
        assert_ne!(native_report.overall.miou, report.overall.miou, "the working width changed nothing");
        out.join("overlays").join(overlay.file_name().unwrap())
    };
    let dimensions = |path: &std::path::Path| imost::core::image::image_dimensions(path).unwrap();
    assert_eq!(dimensions(&overlay), dimensions(&native_overlay));

    // The same weights at the input's size, given the downscaled image, predict what the
    // working-width predictor returns upsampled: bit for bit, by area and by nearest
    // sampling (the shipped config's).
    let weights = out.join("learner.safetensors");
    let at_input = LivePredictor::load(&native, &weights).unwrap();
    let image = walk.load_image(walk.test_frames().next().unwrap()).unwrap();
    let upsampled = |map: &imost::core::ScoreMap| resize_plane(map.values(), map.width(), map.height(), 160, 120);
    let same = |a: &[f32], b: &[f32]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let nearest = image::imageops::resize(&image, 80, 60, image::imageops::FilterType::Nearest);
    let mut maps = Vec::new();
    for (downscale, working_image) in [(Downscale::Area, area_image(&image, 80, 60)), (Downscale::Nearest, nearest)] {
        let at_width = LivePredictor::load(&default_at(WorkingWidth::Pixels(80), downscale), &weights).unwrap();
        let full = at_width.predict(&image).unwrap();
        let small = at_input.predict(&working_image).unwrap();
        assert_eq!((full.traversability.width(), full.traversability.height()), (160, 120));
        assert_eq!((small.traversability.width(), small.traversability.height()), (80, 60));
        let (full_map, small_map) = (full.traversability.values(), upsampled(&small.traversability));
        assert!(same(full_map, &small_map), "{downscale:?}: the traversability differs");
        let (full_confidence, small_confidence) = (full.confidence.unwrap(), small.confidence.unwrap());
        assert!(same(full_confidence.values(), &upsampled(&small_confidence)), "{downscale:?}: the confidence differs");
        maps.push(full.traversability);
    }
    assert!(!same(maps[0].values(), maps[1].values()), "the downscale changed nothing");
    let at_width = LivePredictor::load(&halved, &weights).unwrap();
    // An image no wider than the working width is worked at its own size.
    let narrow = area_image(&image, 64, 48);
    let (a, b) = (at_width.predict(&narrow).unwrap(), at_input.predict(&narrow).unwrap());
    assert!(same(a.traversability.values(), b.traversability.values()), "a narrow image was resampled");
}

#[test]
fn an_annotator_worked_smaller_sees_the_same_ground_and_one_no_smaller_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let walk = five_scenes_walk(dir.path(), 160, 120, 0.1);
    let run_at = |annotate_width: AnnotateWidth| {
        let out = dir.path().join(format!("{annotate_width:?}"));
        let config = default_with(ResolutionConfig { annotate_width, ..ResolutionConfig::default() });
        let report = run(&config, &walk, &RunOptions::quiet(&out)).unwrap();
        (report, std::fs::read(out.join("learner.safetensors")).unwrap())
    };
    let (working, working_weights) = run_at(AnnotateWidth::Working);
    let (wide, wide_weights) = run_at(AnnotateWidth::Pixels(320));
    assert_eq!(wide_weights, working_weights, "an annotator no narrower than the image changed the run");
    assert_eq!(wide.overall, working.overall);

    let (small, small_weights) = run_at(AnnotateWidth::Pixels(80));
    assert_ne!(small_weights, working_weights, "the annotator at 80 pixels wide changed nothing");
    // Scored at the input's size, the masks made at 80×60 and brought back cover the same
    // pixels, and the footprints projected at that size land on the same ground: a camera
    // scaled wrongly would grow the masks from elsewhere.
    let (a, b) = (small.annotation.as_ref().unwrap(), working.annotation.as_ref().unwrap());
    assert_eq!((a.positives, a.negatives), (b.positives, b.negatives), "the masks came back at another size");
    let (small_iou, working_iou) = (a.iou.unwrap(), b.iou.unwrap());
    assert!(small_iou > 0.7 && (small_iou - working_iou).abs() < 0.1, "{small_iou} against {working_iou}");
}

//! FastSAM's decode and prompt path end to end on onnxruntime, over the tiny fixture
//! model `fixtures/make_fastsam_fixtures.py` writes (its docstring derives every mask).
//! Needs the crate feature `onnxruntime` and `ORT_DYLIB_PATH` (`cargo xtask setup-onnxruntime`).
#![cfg(feature = "onnxruntime")]

use std::path::PathBuf;

use imost_annotators::FastSamConfig;
use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::footprint::PromptPoint;
use imost_core::model::{ModelRunner, Runtime, Tensor, open_model};
use imost_core::{Annotator, FeatureMap, FootprintPrompts, Label, RgbImage};
use imost_ort::OrtRunner;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn tiny() -> FastSamConfig {
    FastSamConfig { image_size: 64, ..FastSamConfig::with_model(fixture("fastsam_tiny.onnx")) }
}

fn build(config: &FastSamConfig) -> Result<Box<dyn Annotator>, imost_core::ConfigError> {
    config.build(&BuildContext { seed: 0, feature_channels: 1 })
}

fn build_error(config: &FastSamConfig) -> imost_core::ConfigError {
    build(config).err().expect("the config must be refused")
}

fn image() -> RgbImage {
    RgbImage::from_fn(32, 24, |x, y| imost_core::image::Rgb([(x * 8) as u8, (y * 10) as u8, 90]))
}

fn annotate(points: &[(f64, f64, bool)]) -> imost_core::Mask {
    let mut prompts = FootprintPrompts::empty(32, 24);
    prompts.points.extend(points.iter().map(|&(x, y, positive)| PromptPoint { x, y, positive }));
    let annotator = build(&tiny()).expect("the fixture builds");
    annotator.annotate(&image(), &FeatureMap::zeros(1, 24, 32), &prompts).expect("annotates")
}

#[test]
fn the_runner_reports_fastsams_interface_and_runs_it() {
    let runner = OrtRunner::open(&fixture("fastsam_tiny.onnx")).unwrap();
    let shapes: Vec<String> = runner.inputs().iter().chain(runner.outputs()).map(ToString::to_string).collect();
    assert_eq!(shapes, ["`images` [1, 3, 64, 64]", "`output0` [1, 37, 6]", "`output1` [1, 32, 16, 16]"]);
    let input = Tensor::new(vec![1, 3, 64, 64], vec![0.5; 3 * 64 * 64]).unwrap();
    let outputs = runner.run(&[("images", &input)]).unwrap();
    assert_eq!(outputs[0].shape, [1, 37, 6]);
    assert_eq!(outputs[0].data[4 * 6], 0.9, "anchor 0's score");
    assert_eq!(outputs[1].data[0], 10.0, "prototype 0, top left");
    let wrong = Tensor::new(vec![1, 3, 32, 32], vec![0.0; 3 * 32 * 32]).unwrap();
    let message = runner.run(&[("images", &wrong)]).unwrap_err().to_string();
    assert!(message.contains("[1, 3, 64, 64]") && message.contains("[1, 3, 32, 32]"), "{message}");
    let found = open_model(Runtime::Ort, &fixture("fastsam_tiny.onnx"), "runtime").unwrap();
    assert_eq!(found.outputs().len(), 2, "the runtime registry opens the same model");
}

#[test]
fn everything_mode_gives_the_hand_computed_masks() {
    let runner = OrtRunner::open(&fixture("fastsam_tiny.onnx")).unwrap();
    let fastsam = imost_annotators::FastSam::new(tiny(), Box::new(runner)).unwrap();
    let candidates = fastsam.candidates(&image()).unwrap();
    let left_half: Vec<u32> = (0..24).flat_map(|y| (0..16).map(move |x| y * 32 + x)).collect();
    let everything: Vec<u32> = (0..32 * 24).collect();
    let corner: Vec<u32> = (16..24).flat_map(|y| (24..32).map(move |x| y * 32 + x)).collect();
    // Score order: anchor 0, then 2 (made the full image), then 3; 1 lost NMS, 4 the
    // confidence filter, 5 had an empty mask.
    assert_eq!(candidates.masks, [left_half, everything, corner]);
}

#[test]
fn point_prompts_follow_fastsams_rule() {
    let count = |mask: &imost_core::Mask| mask.count(Label::Traversable);
    // A positive point in the full-image mask selects everything, as FastSAM does.
    assert_eq!(count(&annotate(&[(28.5, 20.5, true)])), 768);
    // The full-image mask takes the last point inside it (negative): only the left half.
    let mask = annotate(&[(5.5, 5.5, true), (28.5, 20.5, false)]);
    assert_eq!(count(&mask), 384);
    assert!((0..24).all(|y| (0..16).all(|x| mask.get(x, y) == Label::Traversable)));
    // Smaller masks override larger ones: the left half is cleared, the rest kept.
    let mask = annotate(&[(5.5, 5.5, false), (28.5, 20.5, true)]);
    assert_eq!(count(&mask), 384);
    assert!((0..24).all(|y| (16..32).all(|x| mask.get(x, y) == Label::Traversable)));
    assert_eq!(mask.get(0, 0), Label::NotTraversable);
    assert_eq!(annotate(&[]).count(Label::Unknown), 768, "no footprint, no opinion");
}

#[test]
fn a_model_of_the_wrong_layout_or_size_is_refused_naming_both_shapes() {
    let wrong = FastSamConfig { image_size: 64, ..FastSamConfig::with_model(fixture("fastsam_wrong_layout.onnx")) };
    let error = build_error(&wrong);
    assert_eq!(error.key, "model");
    let message = error.to_string();
    assert!(message.contains("`output0` [1, 36, 6]") && message.contains("4 + classes + 32"), "{message}");
    let message = build_error(&FastSamConfig { image_size: 1024, ..tiny() }).to_string();
    assert!(message.contains("[1, 3, 1024, 1024]") && message.contains("`images` [1, 3, 64, 64]"), "{message}");
    let message = build_error(&FastSamConfig::with_model(fixture("missing.onnx"))).to_string();
    assert!(message.contains("missing.onnx"), "{message}");
    let garbage = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(garbage.path(), b"not a model").unwrap();
    let message = build_error(&FastSamConfig::with_model(garbage.path())).to_string();
    assert!(message.contains(&garbage.path().display().to_string()), "{message}");
}

//! A user's ONNX backbone as a feature extractor, on onnxruntime, over the tiny fixture
//! `fixtures/make_backbone_fixture.py` writes (8×8 average pooling plus a grey channel).
//! Needs the crate feature `onnxruntime` and `ORT_DYLIB_PATH`.
#![cfg(feature = "onnxruntime")]

use std::path::PathBuf;

use imost_core::config::{BuildContext, ExtractorConfig};
use imost_core::image::Rgb;
use imost_core::{FeatureExtractor, RgbImage};
use imost_extractors::OnnxBackboneConfig;
use imost_ort as _;

fn config() -> OnnxBackboneConfig {
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/backbone_tiny.onnx");
    OnnxBackboneConfig { input_size: [32, 32], ..OnnxBackboneConfig::with_model(model, 8, 4) }
}

fn build(config: &OnnxBackboneConfig) -> Result<Box<dyn FeatureExtractor>, imost_core::ConfigError> {
    config.build(&BuildContext { seed: 0, feature_channels: 0 })
}

#[test]
fn a_uniform_image_gives_its_normalised_colour_everywhere() {
    let extractor = build(&config()).unwrap();
    assert_eq!(extractor.channels(), 4);
    // 48×24 is resized to the 32×32 input; features come back at 48×24.
    let map = extractor.extract(&RgbImage::from_pixel(48, 24, Rgb([255, 0, 51]))).unwrap();
    assert_eq!((map.channels(), map.height(), map.width()), (4, 24, 48));
    let expected = [(1.0 - 0.485) / 0.229, (0.0 - 0.456) / 0.224, (0.2 - 0.406) / 0.225];
    let grey = expected.iter().sum::<f32>() / 3.0;
    for (c, value) in expected.iter().chain([&grey]).enumerate() {
        assert!(map.channel(c).iter().all(|v| (v - value).abs() < 1e-5), "channel {c}: {value}");
    }
}

#[test]
fn a_colour_edge_is_upsampled_back_to_the_image() {
    let extractor = build(&config()).unwrap();
    let image = RgbImage::from_fn(32, 32, |x, _| if x < 16 { Rgb([255, 0, 0]) } else { Rgb([0, 0, 255]) });
    let map = extractor.extract(&image).unwrap();
    let red = map.channel(0);
    let (left, right) = ((1.0 - 0.485) / 0.229, (0.0 - 0.485) / 0.229);
    for y in 0..32 {
        // Output columns 1 and 2 meet at image x = 16; bilinear spreads the step over 12..19.
        assert!((0..12).all(|x| (red[y * 32 + x] - left).abs() < 1e-5), "row {y}");
        assert!((20..32).all(|x| (red[y * 32 + x] - right).abs() < 1e-5), "row {y}");
        let middle = red[y * 32 + 15];
        assert!(right < middle && middle < left, "{middle}");
    }
}

#[test]
fn a_backbone_of_another_shape_is_refused_naming_both() {
    let error = build(&OnnxBackboneConfig { channels: 384, ..config() }).err().expect("refused");
    assert_eq!(error.key, "model");
    let message = error.to_string();
    assert!(message.contains("[1, 384, 4, 4]") && message.contains("`features` [1, 4, 4, 4]"), "{message}");
    let message = build(&OnnxBackboneConfig { input_size: [224, 224], ..config() }).err().expect("refused").to_string();
    assert!(message.contains("[1, 3, 224, 224]") && message.contains("`pixels` [1, 3, 32, 32]"), "{message}");
}

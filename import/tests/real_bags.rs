//! Imports of the real recordings (a T265 bag with odometry and fisheye images, a road
//! bag with bgr8 stereo images and a calibration YAML) that `cargo xtask fetch-samples`
//! puts in the cache; ignored until then (CI fetches them and runs these).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use imost_core::walk::Walk;
use imost_import::messages::RawImage;
use imost_import::recording::for_each_message;
use imost_import::samples::{self, Sample};
use imost_import::wire::WireReader;
use imost_import::{ImportSpec, import};

/// A fetched sample's path; the test fails naming the fetch command when it is missing.
fn sample(sample: &Sample) -> PathBuf {
    samples::path(sample).unwrap_or_else(|e| panic!("{e}"))
}

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// Header stamps of every message on `topic`, in stored order.
fn image_stamps(recording: &Path, topic: &str) -> Vec<i64> {
    let mut stamps = Vec::new();
    for_each_message(recording, |m| {
        if m.topic == topic {
            let mut r = WireReader::new(m.encoding, m.data).unwrap();
            stamps.push(RawImage::read(&mut r).unwrap().header.stamp_ns);
        }
        Ok(())
    })
    .unwrap();
    stamps
}

#[test]
#[ignore = "needs `cargo xtask fetch-samples`"]
fn the_t265_bag_imports_with_odometry_interpolated_at_image_stamps() {
    let bag = sample(&samples::T265_BAG);
    let dir = tempfile::tempdir().unwrap();
    let spec = ImportSpec::from_file(&repo("configs/import/t265-locoffice.toml")).unwrap();
    let report = import(&bag, &dir.path().join("walk"), &spec).unwrap();
    // Three fisheye images; the first precedes the first odometry message.
    assert_eq!((report.images_seen, report.frames_written, report.dropped_outside_poses), (3, 2, 1), "{report}");
    assert_eq!(report.pose_samples, 19);
    let walk = Walk::open(&dir.path().join("walk")).unwrap();
    assert_eq!((walk.meta.camera.width, walk.meta.camera.height), (320, 301), "848×800 scaled to width 320");
    assert_eq!(walk.frames.len(), 2);
    let stamps = image_stamps(&bag, "/camera/fisheye1/image_raw");
    assert!((walk.frames[1].timestamp_s - (stamps[2] - stamps[1]) as f64 * 1e-9).abs() < 1e-9);
    for frame in &walk.frames {
        let image = walk.load_image(frame).unwrap();
        // mono8 → grey RGB, undistorted: the corners the fisheye cannot see are not all black
        // (the pinhole view is inside the fisheye's circle) and the pixels vary.
        assert!(image.pixels().all(|p| p.0[0] == p.0[1] && p.0[1] == p.0[2]));
        assert!(image.get_pixel(0, 0).0[0] > 0 && image.get_pixel(319, 300).0[0] > 0);
        let (min, max) = image.pixels().fold((255, 0), |(lo, hi), p| (p.0[0].min(lo), p.0[0].max(hi)));
        assert!(max - min > 100, "{min}..{max}");
        // The device was held still: the poses are a few millimetres apart and unit.
        assert!(frame.world_from_base.translation.vector.norm() > 1.0);
        assert!((frame.world_from_base.rotation.norm() - 1.0).abs() < 1e-9);
    }
    let moved = walk.frames[1].world_from_base.translation.vector - walk.frames[0].world_from_base.translation.vector;
    assert!(moved.norm() < 0.01, "{moved}");
}

#[test]
#[ignore = "needs `cargo xtask fetch-samples`"]
fn the_road_bag_imports_undistorted_with_a_tum_trajectory() {
    let bag = sample(&samples::UTBM_BAG);
    let dir = tempfile::tempdir().unwrap();
    let topic = "/BB2_9211442/left/image_raw";
    let stamps = image_stamps(&bag, topic);
    assert_eq!(stamps.len(), 5);
    // A straight drive at 10 m/s, starting 0.1 s before the first image.
    let t0 = stamps[0] - 100_000_000;
    let tum: String = (0..10)
        .map(|k| {
            let t = t0 + k * 100_000_000;
            format!("{:.9} {} 0 0 0 0 0 1\n", t as f64 * 1e-9, (t - t0) as f64 * 1e-8)
        })
        .collect();
    std::fs::write(dir.path().join("utbm-road.tum"), tum).unwrap();
    let mut spec = ImportSpec::from_file(&repo("configs/import/utbm-road.toml")).unwrap();
    spec.calibration_file = Some(sample(&samples::UTBM_CALIBRATION));
    spec.base_dir = dir.path().to_owned();
    let report = import(&bag, &dir.path().join("walk"), &spec).unwrap();
    assert_eq!((report.images_seen, report.frames_written), (5, 5), "{report}");
    let expected_travel = (stamps[4] - stamps[0]) as f64 * 1e-8;
    // The TUM file's stamps are printed to the nanosecond but held in f64 seconds.
    assert!((report.travel_m - expected_travel).abs() < 1e-4, "{report}");
    let walk = Walk::open(&dir.path().join("walk")).unwrap();
    assert_eq!((walk.meta.camera.width, walk.meta.camera.height), (320, 240));
    // K scaled from 1024×768, with ROS's integer pixel centres moved to imost's.
    assert!((walk.meta.camera.fx - 831.560994 * 320.0 / 1024.0).abs() < 1e-9);
    assert!((walk.meta.camera.cx - (510.610429 + 0.5) * 320.0 / 1024.0).abs() < 1e-9);
    let x = |i: usize| walk.frames[i].world_from_base.translation.vector.x;
    assert!((x(1) - x(0) - (stamps[1] - stamps[0]) as f64 * 1e-8).abs() < 1e-4);
    // bgr8 read the right way round: the sky (top right) is blue, not orange.
    let image = walk.load_image(&walk.frames[0]).unwrap();
    let mean = |channel: usize| {
        let block: Vec<f64> = (280..300)
            .flat_map(|x| (0..10).map(move |y| (x, y)))
            .map(|(x, y)| f64::from(image.get_pixel(x, y).0[channel]))
            .collect();
        block.iter().sum::<f64>() / block.len() as f64
    };
    assert!(mean(2) > mean(0) + 10.0, "sky R {} B {}", mean(0), mean(2));
    // Undistorted: the barrel lens's image, merely resized, differs from it (most near the
    // borders, where the lens bends most).
    let mut first = None;
    for_each_message(&bag, |m| {
        if m.topic == topic && first.is_none() {
            let mut r = WireReader::new(m.encoding, m.data).unwrap();
            first = Some(imost_import::pixels::decode_raw(&RawImage::read(&mut r).unwrap()).unwrap());
        }
        Ok(())
    })
    .unwrap();
    let plain = image::imageops::resize(&first.unwrap(), 320, 240, image::imageops::FilterType::Triangle);
    let difference = |columns: std::ops::Range<u32>| {
        let n = columns.len() as f64 * 240.0 * 3.0;
        columns
            .flat_map(|x| (0..240).map(move |y| (x, y)))
            .map(|(x, y)| {
                let (a, b) = (image.get_pixel(x, y).0, plain.get_pixel(x, y).0);
                (0..3).map(|c| (f64::from(a[c]) - f64::from(b[c])).abs()).sum::<f64>()
            })
            .sum::<f64>()
            / n
    };
    let (border, centre) = (difference(0..20), difference(150..170));
    assert!(border > 10.0 && border > 2.0 * centre, "border {border}, centre {centre}");
}

#[test]
#[ignore = "needs `cargo xtask fetch-samples`"]
fn a_missing_topic_names_what_the_recording_holds() {
    let bag = sample(&samples::T265_BAG);
    let dir = tempfile::tempdir().unwrap();
    let mut spec = ImportSpec::from_file(&repo("configs/import/t265-locoffice.toml")).unwrap();
    spec.image_topic = "/camera/color/image_raw".into();
    let error = import(&bag, &dir.path().join("walk"), &spec).unwrap_err().to_string();
    assert!(
        error.contains("no image messages on `/camera/color/image_raw`")
            && error.contains("/camera/fisheye1/image_raw (sensor_msgs/Image, 3)"),
        "{error}"
    );
    assert!(!dir.path().join("walk/walk.toml").exists(), "nothing written");
    // A truncated bag is an error naming the file, not a panic.
    let truncated = dir.path().join("truncated.bag");
    let bytes = std::fs::read(&bag).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let spec = ImportSpec::from_file(&repo("configs/import/t265-locoffice.toml")).unwrap();
    let error = import(&truncated, &dir.path().join("walk2"), &spec).unwrap_err().to_string();
    assert!(error.contains("truncated.bag"), "{error}");
}

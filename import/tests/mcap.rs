//! MCAP files the tests write (ROS2 CDR and ROS1 encodings), imported and read back:
//! poses from a /tf chain or odometry, interpolated at image stamps; the mounting from
//! /tf_static; calibration from CameraInfo; raw and PNG-compressed images; the counts of
//! dropped images; downsampling by distance.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;

use imost_core::RgbImage;
use imost_core::walk::Walk;
use imost_import::messages::{CameraInfo, CompressedImage, Header, RawImage, StampedTransform};
use imost_import::wire::{Encoding, WireWriter};
use imost_import::{ImportSpec, IntrinsicsToml, import};
use nalgebra::{UnitQuaternion, Vector3};

const SECOND: i64 = 1_000_000_000;
const T0: i64 = 1_700_000_000 * SECOND;

/// Recording time of the images, seconds after T0: one before the poses, one out of
/// order, one after them.
const IMAGE_TIMES: [f64; 8] = [0.95, 1.05, 1.15, 1.10, 1.25, 1.35, 1.45, 2.05];

fn header(seconds: f64, frame: &str) -> Header {
    Header { stamp_ns: T0 + (seconds * 1e9).round() as i64, frame_id: frame.into() }
}

fn picture(k: usize) -> RgbImage {
    RgbImage::from_fn(64, 48, |x, y| image::Rgb([(k * 20) as u8, (x * 4) as u8, (y * 5) as u8]))
}

/// The robot drives along x at 1 m/s, turning at 0.5 rad/s, from 1 s to 2 s.
fn odom_from_base(seconds: f64) -> StampedTransform {
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), (seconds - 1.0) * 0.5);
    StampedTransform {
        header: header(seconds, "odom"),
        child: "base".into(),
        translation: [seconds - 1.0, 0.0, 0.0],
        rotation_xyzw: [q.i, q.j, q.k, q.w],
    }
}

const MOUNT: [f64; 3] = [0.3, 0.0, 0.2];
const OPTICAL: [f64; 4] = [-0.5, 0.5, -0.5, 0.5];

struct Recorder {
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    encoding: Encoding,
    channels: BTreeMap<String, u16>,
    sequence: u32,
}

impl Recorder {
    fn new(path: &Path, encoding: Encoding) -> Self {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        Self { writer: mcap::Writer::new(file).unwrap(), encoding, channels: BTreeMap::new(), sequence: 0 }
    }

    fn write(&mut self, topic: &str, datatype: &str, seconds: f64, encode: impl FnOnce(&mut WireWriter)) {
        let (schema_name, schema_encoding, message_encoding) = match self.encoding {
            Encoding::Cdr => (datatype.replacen('/', "/msg/", 1), "ros2msg", "cdr"),
            Encoding::Ros1 => (datatype.to_owned(), "ros1msg", "ros1"),
        };
        let channel = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let schema = self.writer.add_schema(&schema_name, schema_encoding, b"# definition not needed").unwrap();
                let id = self.writer.add_channel(schema, topic, message_encoding, &BTreeMap::new()).unwrap();
                self.channels.insert(topic.to_owned(), id);
                id
            }
        };
        let mut w = WireWriter::new(self.encoding);
        encode(&mut w);
        let time = (T0 + (seconds * 1e9) as i64) as u64;
        self.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: time,
            publish_time: time,
        };
        self.writer.write_to_known_channel(&header, &w.finish()).unwrap();
    }

    fn finish(mut self) {
        self.writer.finish().unwrap();
    }
}

fn camera_info() -> CameraInfo {
    CameraInfo {
        header: header(0.0, "camera"),
        height: 48,
        width: 64,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [50.0, 0.0, 31.5, 0.0, 50.0, 23.5, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [50.0, 0.0, 31.5, 0.0, 0.0, 50.0, 23.5, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// A ROS2 recording: tf, tf_static, camera info and raw rgb8 images, in CDR.
fn write_ros2(path: &Path) {
    let mut rec = Recorder::new(path, Encoding::Cdr);
    let mount = StampedTransform {
        header: header(0.0, "base"),
        child: "camera".into(),
        translation: MOUNT,
        rotation_xyzw: OPTICAL,
    };
    rec.write("/tf_static", "tf2_msgs/TFMessage", 0.0, |w| StampedTransform::write_tf(&[mount], w));
    rec.write("/camera/camera_info", "sensor_msgs/CameraInfo", 0.0, |w| camera_info().write(w));
    let mut events: Vec<(f64, usize)> = (0..=10).map(|k| (1.0 + k as f64 * 0.1, usize::MAX)).collect();
    events.extend(IMAGE_TIMES.iter().enumerate().map(|(k, &t)| (t, k)));
    // Stored in arrival order, except the out-of-order image, which arrives late.
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let late = events.iter().position(|e| e.1 == 3).unwrap();
    let late = events.remove(late);
    let after = events.iter().position(|e| e.1 == 4).unwrap();
    events.insert(after, late);
    for (t, k) in events {
        if k == usize::MAX {
            rec.write("/tf", "tf2_msgs/TFMessage", t, |w| StampedTransform::write_tf(&[odom_from_base(t)], w));
        } else {
            let pixels = picture(k).into_raw();
            let image = RawImage {
                header: header(t, "camera"),
                height: 48,
                width: 64,
                encoding: "rgb8".into(),
                is_bigendian: false,
                step: 64 * 3,
                data: &pixels,
            };
            rec.write("/camera/image", "sensor_msgs/Image", t + 0.01, |w| image.write(w));
        }
    }
    rec.finish();
}

fn tf_spec() -> ImportSpec {
    ImportSpec {
        image_topic: "/camera/image".into(),
        camera_info_topic: Some("/camera/camera_info".into()),
        world_frame: Some("odom".into()),
        base_frame: Some("base".into()),
        camera_frame: Some("camera".into()),
        ..ImportSpec::default()
    }
}

#[test]
fn a_ros2_mcap_imports_with_tf_poses_slerped_at_image_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("walk.mcap");
    write_ros2(&recording);
    let report = import(&recording, &dir.path().join("walk"), &tf_spec()).unwrap();
    assert_eq!(report.images_seen, 8);
    assert_eq!((report.dropped_outside_poses, report.dropped_out_of_order), (2, 1), "{report}");
    assert_eq!(report.frames_written, 5);
    let walk = Walk::open(&dir.path().join("walk")).unwrap();
    assert_eq!(walk.meta.camera.cx, 32.0, "CameraInfo's cx 31.5 in imost's pixel convention");
    let mount = walk.meta.base_from_camera;
    assert!((mount.translation.vector - Vector3::from(MOUNT)).norm() < 1e-12);
    let kept = [1usize, 2, 4, 5, 6];
    for (frame, &k) in walk.frames.iter().zip(&kept) {
        let t = IMAGE_TIMES[k];
        assert!((frame.timestamp_s - (t - IMAGE_TIMES[1])).abs() < 1e-6);
        let pose = frame.world_from_base;
        assert!((pose.translation.vector.x - (t - 1.0)).abs() < 1e-9, "frame {k}: {pose}");
        assert!((pose.rotation.angle() - (t - 1.0) * 0.5).abs() < 1e-9, "slerp between tf samples");
        assert_eq!(walk.load_image(frame).unwrap(), picture(k), "lossless: PNG, no distortion, no resize");
    }

    // Downsampled to one frame per 0.15 m: 1.05, 1.25, 1.45 (the late 1.10 is now within
    // 0.15 m of the last kept frame, so it counts as downsampled).
    let spec = ImportSpec { every_m: Some(0.15), ..tf_spec() };
    let report = import(&recording, &dir.path().join("sparse"), &spec).unwrap();
    assert_eq!((report.frames_written, report.dropped_by_downsampling), (3, 3), "{report}");
    assert!((report.travel_m - 0.4).abs() < 1e-9);

    // Frames that are not connected are refused with what the tree holds.
    let spec = ImportSpec { world_frame: Some("map".into()), ..tf_spec() };
    let error = import(&recording, &dir.path().join("bad"), &spec).unwrap_err().to_string();
    assert!(error.contains("no tf chain from `base` to `map`"), "{error}");
    // An existing walk is never overwritten.
    let error = import(&recording, &dir.path().join("walk"), &tf_spec()).unwrap_err().to_string();
    assert!(error.contains("already holds a walk"), "{error}");
}

#[test]
fn a_ros1_mcap_with_odometry_and_png_compressed_images_imports() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("ros1.mcap");
    let mut rec = Recorder::new(&recording, Encoding::Ros1);
    for k in 0..=10 {
        let t = 1.0 + k as f64 * 0.1;
        let odometry = StampedTransform { header: header(t, "odom"), ..odom_from_base(t) };
        rec.write("/odom", "nav_msgs/Odometry", t, |w| odometry.write_odometry(w));
    }
    for k in 0..4 {
        let t = 1.05 + k as f64 * 0.2;
        let mut png = Vec::new();
        picture(k).write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        let image = CompressedImage { header: header(t, "camera"), format: "rgb8; png compressed".into(), data: &png };
        rec.write("/camera/image/compressed", "sensor_msgs/CompressedImage", t, |w| image.write(w));
    }
    rec.finish();
    let spec = ImportSpec {
        image_topic: "/camera/image/compressed".into(),
        pose_topic: Some("/odom".into()),
        intrinsics: Some(IntrinsicsToml {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 23.5,
            distortion_model: String::new(),
            distortion: Vec::new(),
        }),
        base_from_camera: Some(imost_core::geometry::PoseToml { translation: MOUNT, rotation_xyzw: OPTICAL }),
        width: Some(32),
        ..ImportSpec::default()
    };
    let report = import(&recording, &dir.path().join("walk"), &spec).unwrap();
    assert_eq!((report.frames_written, report.pose_samples), (4, 11), "{report}");
    let walk = Walk::open(&dir.path().join("walk")).unwrap();
    assert_eq!((walk.meta.camera.width, walk.meta.camera.height), (32, 24), "width alone keeps the aspect");
    let image = walk.load_image(&walk.frames[2]).unwrap();
    assert_eq!(image.get_pixel(0, 0).0[0], 40, "picture 2's red channel survives PNG and the resize");
    assert!((walk.frames[3].world_from_base.translation.vector.x - 0.65).abs() < 1e-9);
}

//! Recordings into walks (`imost import`): a ROS1 bag or an MCAP file, with the topics
//! named in an [`ImportSpec`], becomes an `imost-walk/1` folder of undistorted train
//! frames with `world_from_base` interpolated at each image's stamp.
//!
//! Two passes over the recording: the first gathers poses, tf and calibration (small),
//! the second decodes and writes images one by one, so a recording of any length is
//! imported in the memory of a few images.

pub mod calibration;
pub mod messages;
pub mod pixels;
pub mod poses;
pub mod recording;
pub mod samples;
pub mod spec;
pub mod wire;

use std::path::Path;

use imost_core::walk::{NewFrame, Split, WalkMeta, WalkWriter};
use imost_core::{Error, Pose, Result, RgbImage};

use crate::calibration::Calibration;
use crate::messages::{CameraInfo, CompressedImage, RawImage, StampedTransform};
use crate::poses::{PoseTrack, TfTree};
use crate::recording::{RecordedMessage, for_each_message, topics};
pub use crate::spec::{ImportSpec, IntrinsicsToml};
use crate::wire::WireReader;

/// What an import did, for the user and for tests.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ImportReport {
    /// Messages on the image topic.
    pub images_seen: usize,
    pub frames_written: usize,
    /// Images before the first or after the last pose.
    pub dropped_outside_poses: usize,
    /// Images whose stamp is earlier than one already written.
    pub dropped_out_of_order: usize,
    /// Images skipped by `every_m` or `rate_hz`.
    pub dropped_by_downsampling: usize,
    pub pose_samples: usize,
    /// Seconds from the first to the last written frame.
    pub duration_s: f64,
    /// Distance travelled over the written frames, metres.
    pub travel_m: f64,
}

impl std::fmt::Display for ImportReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} images written ({:.2} s, {:.2} m); dropped: {} outside the poses' time range, {} out of order, \
             {} by downsampling; {} pose samples",
            self.frames_written,
            self.images_seen,
            self.duration_s,
            self.travel_m,
            self.dropped_outside_poses,
            self.dropped_out_of_order,
            self.dropped_by_downsampling,
            self.pose_samples
        )
    }
}

/// Where poses come from, once gathered.
enum PoseSource {
    Track(PoseTrack),
    Tf { tree: TfTree, world: String, base: String },
}

impl PoseSource {
    fn at(&self, stamp_ns: i64) -> std::result::Result<Option<Pose>, String> {
        match self {
            Self::Track(track) => Ok(track.at(stamp_ns)),
            Self::Tf { tree, world, base } => tree.lookup(world, base, stamp_ns),
        }
    }
}

/// What the first pass gathers.
#[derive(Default)]
struct Gathered {
    track: PoseTrack,
    tree: TfTree,
    camera_info: Option<CameraInfo>,
    images: usize,
}

fn stamp_of(header_ns: i64, message: &RecordedMessage<'_>) -> i64 {
    if header_ns != 0 { header_ns } else { message.log_time_ns as i64 }
}

/// Imports `recording` into a new walk at `out` as `spec` says.
pub fn import(recording: &Path, out: &Path, spec: &ImportSpec) -> Result<ImportReport> {
    spec.validate()?;
    if out.join("walk.toml").exists() {
        return Err(Error::InvalidInput(format!("{} already holds a walk; choose another --out", out.display())));
    }
    let topic_error = |what: &str, topic: &str| -> Error {
        let listing = topics(recording)
            .map(|t| t.iter().map(|(name, ty, n)| format!("{name} ({ty}, {n})")).collect::<Vec<_>>().join(", "))
            .unwrap_or_default();
        Error::parse(recording, None, None, format!("no {what} messages on `{topic}`; the recording holds: {listing}"))
    };
    let at_message = |m: &RecordedMessage<'_>, what: String| {
        Error::parse(recording, None, Some(m.topic), format!("message at {} ns: {what}", m.log_time_ns))
    };

    // Pass 1: poses, tf, calibration, and a count of images.
    let mut gathered = Gathered::default();
    for_each_message(recording, |m| {
        if m.topic == spec.image_topic {
            gathered.images += 1;
        } else if Some(m.topic) == spec.pose_topic.as_deref() {
            let mut r = WireReader::new(m.encoding, m.data).map_err(|e| at_message(&m, e.0))?;
            let pose = match m.datatype {
                "nav_msgs/Odometry" => StampedTransform::read_odometry(&mut r),
                "geometry_msgs/PoseStamped" | "geometry_msgs/PoseWithCovarianceStamped" => {
                    StampedTransform::read_pose_stamped(&mut r)
                }
                other => {
                    return Err(at_message(
                        &m,
                        format!("poses must be nav_msgs/Odometry or geometry_msgs/PoseStamped, found {other}"),
                    ));
                }
            }
            .map_err(|e| at_message(&m, e.0))?;
            gathered
                .track
                .push(stamp_of(pose.header.stamp_ns, &m), pose.translation, pose.rotation_xyzw)
                .map_err(|e| at_message(&m, e))?;
        } else if m.topic == "/tf" || m.topic == "/tf_static" {
            let mut r = WireReader::new(m.encoding, m.data).map_err(|e| at_message(&m, e.0))?;
            for t in StampedTransform::read_tf(&mut r).map_err(|e| at_message(&m, e.0))? {
                gathered
                    .tree
                    .add(
                        &t.header.frame_id,
                        &t.child,
                        stamp_of(t.header.stamp_ns, &m),
                        t.translation,
                        t.rotation_xyzw,
                        m.topic == "/tf_static",
                    )
                    .map_err(|e| at_message(&m, e))?;
            }
        } else if Some(m.topic) == spec.camera_info_topic.as_deref() && gathered.camera_info.is_none() {
            let mut r = WireReader::new(m.encoding, m.data).map_err(|e| at_message(&m, e.0))?;
            gathered.camera_info = Some(CameraInfo::read(&mut r).map_err(|e| at_message(&m, e.0))?);
        }
        Ok(())
    })?;
    if gathered.images == 0 {
        return Err(topic_error("image", &spec.image_topic));
    }
    gathered.tree.sort();
    gathered.track.sort();
    let first_pose_ns = gathered.track.range().map_or(0, |r| r.0);
    let base_from_camera = match (&spec.base_from_camera, &spec.camera_frame) {
        (Some(pose), _) => pose.to_pose().map_err(|m| spec.error("base_from_camera", m))?,
        (None, Some(camera)) => {
            let base = spec.base_frame.as_deref().unwrap_or_default();
            gathered
                .tree
                .lookup(base, camera, first_pose_ns)
                .map_err(|m| spec.error("camera_frame", m))?
                .ok_or_else(|| spec.error("camera_frame", format!("no tf from `{base}` to `{camera}` at the start")))?
        }
        (None, None) => return Err(spec.error("base_from_camera", spec::NO_MOUNTING)),
    };
    let calibration = match (&spec.camera_info_topic, &spec.calibration_file, &spec.intrinsics) {
        (Some(topic), ..) => {
            let info = gathered.camera_info.ok_or_else(|| topic_error("camera info", topic))?;
            Calibration::from_camera_info(&info)
                .map_err(|m| Error::parse(recording, None, Some(topic), format!("bad CameraInfo: {m}")))?
        }
        (None, Some(file), _) => Calibration::from_yaml_file(&spec.resolve(file))?,
        (None, None, Some(values)) => values.calibration().map_err(|m| spec.error("intrinsics", m))?,
        (None, None, None) => return Err(spec.error("intrinsics", spec::NO_CALIBRATION)),
    };
    let poses = match (&spec.pose_topic, &spec.poses_file) {
        (Some(topic), _) => {
            if gathered.track.is_empty() {
                return Err(topic_error("pose", topic));
            }
            PoseSource::Track(gathered.track)
        }
        (None, Some(file)) => PoseSource::Track(spec::read_tum(&spec.resolve(file))?),
        (None, None) => PoseSource::Tf {
            tree: gathered.tree,
            world: spec.world_frame.clone().unwrap_or_default(),
            base: spec.base_frame.clone().unwrap_or_default(),
        },
    };
    let (width, height) = spec.output_size(&calibration);
    let output_camera = calibration.pinhole().resized(width, height);
    let meta = WalkMeta {
        name: spec.name.clone().unwrap_or_else(|| stem(recording)),
        camera: output_camera,
        base_from_camera,
        base_from_footprint: spec
            .robot
            .base_from_footprint
            .to_pose()
            .map_err(|m| spec.error("robot.base_from_footprint", m))?,
        footprint_width_m: spec.robot.footprint_width_m,
    };
    let scene = spec.scene.clone().unwrap_or_else(|| meta.name.clone());

    // Pass 2: images, in stored order.
    let mut writer = WalkWriter::create(out, &meta)?;
    let pose_samples = match &poses {
        PoseSource::Track(track) => track.len(),
        PoseSource::Tf { .. } => 0,
    };
    let mut report = ImportReport { images_seen: gathered.images, pose_samples, ..ImportReport::default() };
    let mut last: Option<(i64, Pose)> = None;
    let mut first_stamp = None;
    for_each_message(recording, |m| {
        if m.topic != spec.image_topic {
            return Ok(());
        }
        let mut r = WireReader::new(m.encoding, m.data).map_err(|e| at_message(&m, e.0))?;
        let (header_ns, decoded) = match m.datatype {
            "sensor_msgs/Image" => {
                let image = RawImage::read(&mut r).map_err(|e| at_message(&m, e.0))?;
                (image.header.stamp_ns, Decoded::Raw(image))
            }
            "sensor_msgs/CompressedImage" => {
                let image = CompressedImage::read(&mut r).map_err(|e| at_message(&m, e.0))?;
                (image.header.stamp_ns, Decoded::Compressed(image))
            }
            other => {
                return Err(at_message(
                    &m,
                    format!("images must be sensor_msgs/Image or CompressedImage, found {other}"),
                ));
            }
        };
        let stamp = stamp_of(header_ns, &m);
        let Some(world_from_base) = poses.at(stamp).map_err(|e| spec.error("base_frame", e))? else {
            report.dropped_outside_poses += 1;
            return Ok(());
        };
        if let Some((last_stamp, last_pose)) = last {
            if stamp < last_stamp {
                report.dropped_out_of_order += 1;
                return Ok(());
            }
            let moved = (world_from_base.translation.vector - last_pose.translation.vector).norm();
            let waited_s = (stamp - last_stamp) as f64 * 1e-9;
            if spec.every_m.is_some_and(|d| moved < d) || spec.rate_hz.is_some_and(|hz| waited_s < 1.0 / hz) {
                report.dropped_by_downsampling += 1;
                return Ok(());
            }
            report.travel_m += moved;
        }
        let image = decoded.decode().map_err(|e| at_message(&m, e))?;
        let image = calibration.undistort(&image).map_err(|e| at_message(&m, e))?;
        let image = resize(image, width, height);
        let first = *first_stamp.get_or_insert(stamp);
        writer.write(&NewFrame {
            timestamp_s: (stamp - first) as f64 * 1e-9,
            split: Split::Train,
            scene: &scene,
            world_from_base,
            image: &image,
            mask: None,
            novel: None,
            jpeg_quality: spec.jpeg_quality,
        })?;
        report.frames_written += 1;
        report.duration_s = (stamp - first) as f64 * 1e-9;
        last = Some((stamp, world_from_base));
        Ok(())
    })?;
    writer.finish()?;
    Ok(report)
}

enum Decoded<'a> {
    Raw(RawImage<'a>),
    Compressed(CompressedImage<'a>),
}

impl Decoded<'_> {
    fn decode(&self) -> std::result::Result<RgbImage, String> {
        match self {
            Self::Raw(image) => pixels::decode_raw(image),
            Self::Compressed(image) => pixels::decode_compressed(image),
        }
    }
}

fn resize(image: RgbImage, width: u32, height: u32) -> RgbImage {
    if image.dimensions() == (width, height) {
        image
    } else {
        image::imageops::resize(&image, width, height, image::imageops::FilterType::Triangle)
    }
}

fn stem(path: &Path) -> String {
    path.file_stem().map_or_else(|| "imported".to_owned(), |s| s.to_string_lossy().into_owned())
}

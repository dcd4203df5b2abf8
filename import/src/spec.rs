//! What to import, as a small TOML file or `imost import` flags: the topics, where the
//! calibration, the poses and the camera's mounting come from, the output size and the
//! downsampling. Relative paths are relative to the TOML file.

use std::path::{Path, PathBuf};

use imost_core::geometry::PoseToml;
use imost_core::{ConfigError, Error, Result};

use crate::calibration::Calibration;
use crate::poses::PoseTrack;

pub const NO_CALIBRATION: &str = "give one of camera_info_topic, calibration_file or [intrinsics]";
pub const NO_MOUNTING: &str = "give [base_from_camera] or camera_frame (with base_frame, read from /tf_static)";

/// The import TOML (see `configs/import/` and the README).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImportSpec {
    /// The walk's name. Default: the recording's file stem.
    pub name: Option<String>,
    /// The scene label of every frame. Default: the walk's name.
    pub scene: Option<String>,
    /// sensor_msgs/Image or sensor_msgs/CompressedImage.
    pub image_topic: String,
    /// sensor_msgs/CameraInfo (its first message is used).
    pub camera_info_topic: Option<String>,
    /// A ROS camera-calibration YAML file.
    pub calibration_file: Option<PathBuf>,
    /// Calibration values.
    pub intrinsics: Option<IntrinsicsToml>,
    /// nav_msgs/Odometry, geometry_msgs/PoseStamped or PoseWithCovarianceStamped:
    /// `world_from_base`.
    pub pose_topic: Option<String>,
    /// A TUM trajectory (`t tx ty tz qx qy qz qw` per line, seconds): `world_from_base`.
    pub poses_file: Option<PathBuf>,
    /// With neither `pose_topic` nor `poses_file`, poses are the /tf chain from
    /// `base_frame` to `world_frame`.
    pub world_frame: Option<String>,
    pub base_frame: Option<String>,
    /// The camera's (optical) frame, for `base_from_camera` from the tf tree.
    pub camera_frame: Option<String>,
    /// The camera's pose on the robot (optical frame: x right, y down, z forward).
    pub base_from_camera: Option<PoseToml>,
    pub robot: RobotToml,
    /// Output image size. Default: the calibration's.
    pub width: Option<u32>,
    pub height: Option<u32>,
    /// Keep a frame only once the robot has moved this far since the last kept one.
    pub every_m: Option<f64>,
    /// Keep at most this many frames per second.
    pub rate_hz: Option<f64>,
    /// Write JPEG at this quality instead of PNG.
    pub jpeg_quality: Option<u8>,
    /// Where relative paths start: the TOML file's folder (not a key).
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The TOML file, for error messages (not a key).
    #[serde(skip)]
    pub origin: Option<String>,
}

impl Default for ImportSpec {
    fn default() -> Self {
        Self {
            name: None,
            scene: None,
            image_topic: String::new(),
            camera_info_topic: None,
            calibration_file: None,
            intrinsics: None,
            pose_topic: None,
            poses_file: None,
            world_frame: None,
            base_frame: None,
            camera_frame: None,
            base_from_camera: None,
            robot: RobotToml::default(),
            width: None,
            height: None,
            every_m: None,
            rate_hz: None,
            jpeg_quality: None,
            base_dir: PathBuf::from("."),
            origin: None,
        }
    }
}

/// The robot: where its feet touch and how wide its footprint is.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotToml {
    /// Default: 0.5 m below the base (a quadruped's standing height), level.
    pub base_from_footprint: PoseToml,
    /// Default 0.4 m.
    pub footprint_width_m: f64,
}

impl Default for RobotToml {
    fn default() -> Self {
        Self {
            base_from_footprint: PoseToml { translation: [0.0, 0.0, -0.5], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
            footprint_width_m: 0.4,
        }
    }
}

/// Calibration values in the TOML (ROS conventions: pixel centres on integers).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsToml {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub distortion_model: String,
    #[serde(default)]
    pub distortion: Vec<f64>,
}

impl IntrinsicsToml {
    pub fn calibration(&self) -> Result<Calibration, String> {
        Calibration {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: Calibration::distortion(&self.distortion_model, &self.distortion)?,
        }
        .checked()
    }
}

impl ImportSpec {
    /// Reads an import TOML, naming the file and key of anything wrong.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut spec: Self =
            toml::from_str(&text).map_err(|e| Error::parse(path, None, None, e.to_string().trim_end()))?;
        spec.base_dir = path.parent().map(Path::to_owned).unwrap_or_default();
        spec.origin = Some(path.display().to_string());
        Ok(spec)
    }

    /// A config error at `key`, naming the TOML file when there is one.
    pub fn error(&self, key: &str, message: impl Into<String>) -> Error {
        let error = ConfigError::invalid(key, message);
        Error::Config(match &self.origin {
            Some(origin) => error.from_origin(origin.clone()),
            None => error,
        })
    }

    /// `path` relative to the TOML file's folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        if path.is_absolute() { path.to_owned() } else { self.base_dir.join(path) }
    }

    /// Checks that each thing has exactly one source and every number is sensible.
    pub fn validate(&self) -> Result<()> {
        if self.image_topic.is_empty() {
            return Err(self.error("image_topic", "name the image topic (--image-topic)"));
        }
        let calibrations =
            [self.camera_info_topic.is_some(), self.calibration_file.is_some(), self.intrinsics.is_some()];
        match calibrations.iter().filter(|&&b| b).count() {
            0 => return Err(self.error("intrinsics", NO_CALIBRATION)),
            1 => {}
            _ => {
                return Err(
                    self.error("intrinsics", "give only one of camera_info_topic, calibration_file, [intrinsics]")
                );
            }
        }
        match (&self.pose_topic, &self.poses_file) {
            (Some(_), Some(_)) => return Err(self.error("poses_file", "give pose_topic or poses_file, not both")),
            (None, None) if self.world_frame.is_none() || self.base_frame.is_none() => {
                return Err(self.error(
                    "pose_topic",
                    "give pose_topic, poses_file, or world_frame and base_frame for poses from /tf",
                ));
            }
            _ => {}
        }
        match (&self.base_from_camera, &self.camera_frame) {
            (None, None) => return Err(self.error("base_from_camera", NO_MOUNTING)),
            (Some(_), Some(_)) => {
                return Err(self.error("camera_frame", "give base_from_camera or camera_frame, not both"));
            }
            (None, Some(_)) if self.base_frame.is_none() => {
                return Err(self.error("base_frame", "camera_frame needs base_frame to look the camera up from"));
            }
            _ => {}
        }
        for (key, value) in [("every_m", self.every_m), ("rate_hz", self.rate_hz)] {
            if let Some(v) = value {
                imost_core::error::require_positive(key, v).map_err(|e| self.error(key, e.message))?;
            }
        }
        imost_core::error::require_positive("robot.footprint_width_m", self.robot.footprint_width_m)
            .map_err(|e| self.error("robot.footprint_width_m", e.message))?;
        if self.width == Some(0) || self.height == Some(0) {
            return Err(self.error("width", "the output size must be positive"));
        }
        if let Some(q) = self.jpeg_quality.filter(|q| !(1..=100).contains(q)) {
            return Err(self.error("jpeg_quality", format!("must be 1–100, found {q}")));
        }
        Ok(())
    }

    /// The output size: both given, one given (the other keeps the aspect ratio), or the
    /// calibration's.
    pub fn output_size(&self, calibration: &Calibration) -> (u32, u32) {
        let (w, h) = (calibration.width, calibration.height);
        match (self.width, self.height) {
            (Some(width), Some(height)) => (width, height),
            (Some(width), None) => (width, ((u64::from(h) * u64::from(width)) / u64::from(w)).max(1) as u32),
            (None, Some(height)) => (((u64::from(w) * u64::from(height)) / u64::from(h)).max(1) as u32, height),
            (None, None) => (w, h),
        }
    }
}

/// Reads a TUM trajectory file: `timestamp tx ty tz qx qy qz qw` per line, `#` comments.
pub fn read_tum(path: &Path) -> Result<PoseTrack> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut track = PoseTrack::default();
    for (number, line) in text.lines().enumerate() {
        let line_no = Some(number as u64 + 1);
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let values: Vec<f64> = line
            .split_whitespace()
            .map(|v| v.parse::<f64>().map_err(|_| Error::parse(path, line_no, None, format!("`{v}` is not a number"))))
            .collect::<Result<_>>()?;
        let [t, tx, ty, tz, qx, qy, qz, qw] = values[..] else {
            return Err(Error::parse(path, line_no, None, format!("expected 8 values, found {}", values.len())));
        };
        if !t.is_finite() {
            return Err(Error::parse(path, line_no, None, format!("timestamp {t} is not finite")));
        }
        track
            .push((t * 1e9).round() as i64, [tx, ty, tz], [qx, qy, qz, qw])
            .map_err(|m| Error::parse(path, line_no, None, m))?;
    }
    if track.is_empty() {
        return Err(Error::parse(path, None, None, "no poses"));
    }
    track.sort();
    Ok(track)
}

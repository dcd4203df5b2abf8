//! The simulator's input files: scene presets and walk files (TOML).

use std::path::PathBuf;

/// Lighting and sensor of one scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Lighting {
    /// Gain applied to every colour. Default 1.
    pub exposure: f32,
    /// Per-channel gains (R, G, B). Default [1, 1, 1].
    pub white_balance: [f32; 3],
    /// Amplitude of low-frequency shading on the ground (clouds, undulation). Default 0.2.
    pub shading: f32,
    /// Amplitude of per-pixel sensor noise. Default 0.015.
    pub noise: f32,
    /// JPEG quality of the written images; 0 writes PNG. Default 0.
    pub jpeg_quality: u8,
    /// Distance at which haze hides 63 % of the ground, metres. Default 150.
    pub haze_m: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Self { exposure: 1.0, white_balance: [1.0; 3], shading: 0.2, noise: 0.015, jpeg_quality: 0, haze_m: 150.0 }
    }
}

/// Which side of the walked path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

/// The shape of a ground region.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Shape {
    /// A strip `width_m` wide centred on the walked path, optionally only between two
    /// path lengths `along_m = [from, to]`.
    Path {
        width_m: f64,
        along_m: Option<[f64; 2]>,
    },
    /// Everything on one side of the path farther than `beyond_m` from it.
    Side {
        side: Side,
        beyond_m: f64,
    },
    Circle {
        centre: [f64; 2],
        radius_m: f64,
    },
    /// A simple polygon, vertices in order.
    Polygon {
        points: Vec<[f64; 2]>,
    },
}

/// A ground region: later regions cover earlier ones.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegionSpec {
    pub material: String,
    #[serde(flatten)]
    pub shape: Shape,
}

/// A box obstacle standing on the ground (walls, buildings, furniture).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    pub material: String,
    /// Centre of the footprint on the ground.
    pub centre: [f64; 2],
    /// Length (along its yaw), width, height, metres.
    pub size_m: [f64; 3],
    #[serde(default)]
    pub yaw_deg: f64,
}

/// Bushes scattered beside the path: camera-facing, alpha-tested sprites.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BushSpec {
    #[serde(default = "foliage")]
    pub material: String,
    pub count: usize,
    /// Distance from the path centre, metres, drawn uniformly in this range, either side.
    pub lateral_m: [f64; 2],
    /// Bush radius range, metres.
    pub radius_m: [f64; 2],
    #[serde(default)]
    pub seed: u32,
}

fn foliage() -> String {
    "foliage".into()
}

/// A person standing beside or on the path: a camera-facing, alpha-tested sprite of a
/// head, a torso with arms and two legs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonSpec {
    /// Where the feet stand.
    pub centre: [f64; 2],
    pub height_m: f64,
    pub shirt: String,
    pub trousers: String,
    pub skin: String,
}

/// A shadow on the ground (of a hedge, a building, a tree): the light there is
/// multiplied by `1 − darkness`; the ground truth is unchanged.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShadowSpec {
    /// In (0, 1).
    pub darkness: f32,
    #[serde(flatten)]
    pub shape: Shape,
}

/// One scene: its ground, its path, what stands beside it, its light.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    pub name: String,
    /// Material everywhere no region covers.
    pub ground: String,
    /// Colour above the horizon (a ceiling indoors).
    #[serde(default = "default_sky")]
    pub sky: [f32; 3],
    /// The path the robot walks, through these ground points (Catmull–Rom spline).
    pub waypoints: Vec<[f64; 2]>,
    #[serde(default)]
    pub lighting: Lighting,
    #[serde(default)]
    pub regions: Vec<RegionSpec>,
    #[serde(default)]
    pub boxes: Vec<BoxSpec>,
    #[serde(default)]
    pub bushes: Vec<BushSpec>,
    #[serde(default)]
    pub people: Vec<PersonSpec>,
    /// Shadows on the ground: they darken it and change no material.
    #[serde(default)]
    pub shadows: Vec<ShadowSpec>,
    /// Varies textures' noise and the bushes between scenes.
    #[serde(default)]
    pub seed: u32,
}

fn default_sky() -> [f32; 3] {
    [0.74, 0.82, 0.92]
}

/// The robot's camera. Default: a RealSense D435 colour camera at 640×480 (fx ≈ 615)
/// scaled to 320×240, 0.6 m above the ground, pitched 15° down.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSpec {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Pitch below the base's forward axis, degrees.
    pub pitch_deg: f64,
    /// Camera position in the base frame, metres.
    pub mount_m: [f64; 3],
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
            fx: 307.5,
            fy: 307.5,
            cx: 160.0,
            cy: 120.0,
            pitch_deg: 15.0,
            mount_m: [0.35, 0.0, 0.15],
        }
    }
}

impl CameraSpec {
    /// The same camera at another resolution (intrinsics scaled).
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let (sx, sy) = (f64::from(width) / f64::from(self.width), f64::from(height) / f64::from(self.height));
        Self { width, height, fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy, ..self.clone() }
    }
}

/// Odometry errors: what `frames.csv` says, while the image is rendered from the truth.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometrySpec {
    /// Heading drift, degrees per metre walked. Default 0.
    pub yaw_drift_deg_per_m: f64,
    /// White noise on each step's heading, degrees (accumulates). Default 0.
    pub yaw_noise_deg: f64,
    /// White noise on each step's translation, metres (accumulates). Default 0.
    pub step_noise_m: f64,
}

/// A scene of a walk: a preset or a file, and how many frames it gets.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneEntry {
    /// A built-in preset (`imost_sim::PRESETS`).
    pub preset: Option<String>,
    /// A scene file, relative to the walk file.
    pub file: Option<PathBuf>,
    pub train_frames: usize,
    pub test_frames: usize,
}

/// A walk file: the scenes in the order they are walked.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkFile {
    pub name: String,
    #[serde(default)]
    pub seed: u32,
    #[serde(default)]
    pub camera: CameraSpec,
    #[serde(default)]
    pub odometry: OdometrySpec,
    pub scenes: Vec<SceneEntry>,
}

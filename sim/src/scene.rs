//! Scenes and walks: where the path runs, what lies beside it, how the robot walks it,
//! and writing the whole walk in the `imost-walk/1` format.

use std::f64::consts::PI;
use std::path::Path;

use imost_core::geometry::{PinholeCamera, pose_from_parts};
use imost_core::walk::{NewFrame, Split, WalkMeta, WalkWriter};
use imost_core::{Pose, Result};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

use crate::material::{Material, Pattern};
use crate::render::render_frame;

/// One scene: a winding path of one material between two others.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneSpec {
    pub name: String,
    /// The material the robot walks on.
    pub path: Material,
    /// Ground left and right of the path.
    pub left: Material,
    pub right: Material,
    pub path_half_width_m: f64,
    /// The path centre is y = amplitude · sin(2π x / wavelength).
    pub amplitude_m: f64,
    pub wavelength_m: f64,
    pub train_frames: usize,
    pub test_frames: usize,
    /// Colour gain of the camera in this scene.
    pub exposure: f32,
    /// Sensor noise amplitude (in [0, 1] colour units).
    pub noise: f32,
    pub sky: [f32; 3],
    pub seed: u32,
}

impl SceneSpec {
    /// Lateral centre of the path at x.
    pub fn path_centre(&self, x: f64) -> f64 {
        self.amplitude_m * (2.0 * PI * x / self.wavelength_m).sin()
    }

    /// Heading (yaw) of the path at x.
    pub fn path_heading(&self, x: f64) -> f64 {
        (self.amplitude_m * 2.0 * PI / self.wavelength_m * (2.0 * PI * x / self.wavelength_m).cos()).atan()
    }

    /// The material at ground point (x, y) in scene coordinates, and whether it is the path.
    pub fn material_at(&self, x: f64, y: f64) -> (&Material, bool) {
        let lateral = y - self.path_centre(x);
        if lateral.abs() <= self.path_half_width_m {
            (&self.path, true)
        } else if lateral > 0.0 {
            (&self.left, false)
        } else {
            (&self.right, false)
        }
    }
}

/// A walk: camera, robot and the scenes in the order they are walked.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WalkSpec {
    pub name: String,
    pub camera: PinholeCamera,
    /// Camera pitch below the base's forward axis, degrees.
    pub camera_pitch_deg: f64,
    /// Distance between consecutive train frames, metres.
    pub step_m: f64,
    pub scenes: Vec<SceneSpec>,
}

/// Scenes are laid out this far apart along x so the trajectory jumps between them.
const SCENE_SPACING_M: f64 = 10_000.0;
const BASE_HEIGHT_M: f64 = 0.45;

impl WalkSpec {
    /// The walk's `walk.toml` content.
    pub fn meta(&self) -> WalkMeta {
        // Optical axes (x right, y down, z forward) on the base, then pitched down.
        let optical = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.5, -0.5, 0.5, -0.5));
        let pitch = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.camera_pitch_deg.to_radians());
        WalkMeta {
            name: self.name.clone(),
            camera: self.camera,
            base_from_camera: Pose::from_parts(Translation3::new(0.35, 0.0, 0.15), pitch * optical),
            base_from_footprint: Pose::translation(0.0, 0.0, -BASE_HEIGHT_M),
            footprint_width_m: 0.3,
        }
    }

    /// Renders every frame and writes the walk to `out`.
    pub fn render(&self, out: &Path) -> Result<()> {
        render_walk(self, out)
    }
}

/// The robot's base pose at path coordinate x of `scene` (number `index` in the walk),
/// `lateral_m` off the centre line, yawed by `yaw_offset`, at gait phase `phase`.
fn base_pose(scene: &SceneSpec, index: usize, x: f64, lateral_m: f64, yaw_offset: f64, phase: f64) -> Pose {
    let yaw = scene.path_heading(x) + yaw_offset;
    let y = scene.path_centre(x) + lateral_m;
    // Trot: the base bobs twice per stride and rocks in pitch and roll.
    let bob = 0.01 * (4.0 * PI * phase).sin();
    let pitch = 0.015 * (2.0 * PI * phase).cos();
    let roll = 0.02 * (2.0 * PI * phase).sin();
    let rotation = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    let q = rotation.quaternion();
    pose_from_parts([x + index as f64 * SCENE_SPACING_M, y, BASE_HEIGHT_M + bob], [q.i, q.j, q.k, q.w])
        .unwrap_or_else(|_| Pose::identity())
}

/// Renders `spec` into a walk folder at `out`: per scene, the train pass along the path
/// centre, then a second pass (split `test`) offset sideways and in heading.
pub fn render_walk(spec: &WalkSpec, out: &Path) -> Result<()> {
    let meta = spec.meta();
    let mut writer = WalkWriter::create(out, &meta)?;
    let mut time_s = 0.0;
    let mut frame_seed = 0u32;
    for (index, scene) in spec.scenes.iter().enumerate() {
        let mut emit = |writer: &mut WalkWriter, world_from_base: Pose, split: Split, time_s: f64| -> Result<()> {
            frame_seed += 1;
            let world_from_camera = world_from_base * meta.base_from_camera;
            // The scene's own coordinates: undo the spacing offset.
            let scene_from_world = Pose::translation(-(index as f64) * SCENE_SPACING_M, 0.0, 0.0);
            let (image, mask) = render_frame(scene, &meta.camera, &(scene_from_world * world_from_camera), frame_seed);
            writer.write(&NewFrame {
                timestamp_s: time_s,
                split,
                scene: &scene.name,
                world_from_base,
                image: &image,
                mask: Some(&mask),
            })
        };
        for k in 0..scene.train_frames {
            let x = k as f64 * spec.step_m;
            let phase = x / 0.6; // one stride per 0.6 m
            emit(&mut writer, base_pose(scene, index, x, 0.0, 0.0, phase), Split::Train, time_s)?;
            time_s += 0.1;
        }
        let length = scene.train_frames as f64 * spec.step_m;
        for k in 0..scene.test_frames {
            let x = (k as f64 + 0.5) / scene.test_frames as f64 * length;
            let side = if k % 2 == 0 { 1.0 } else { -1.0 };
            let pose = base_pose(scene, index, x, 0.6 * scene.path_half_width_m * side, 0.12 * side, 0.25);
            emit(&mut writer, pose, Split::Test, time_s)?;
            time_s += 0.1;
        }
        time_s += 5.0;
    }
    writer.finish()
}

fn material(
    name: &str,
    colour: [f32; 3],
    accent: [f32; 3],
    scale_m: f32,
    pattern: Pattern,
    traversable: bool,
) -> Material {
    Material { name: name.into(), colour, accent, scale_m, pattern, traversable }
}

/// The built-in demo walk: three scenes of unequal length (park, street, garden), each
/// with its own traversable material, at `width`×`height`. `frames_scale` multiplies the
/// number of frames per scene (1.0: 60, 30 and 45 train frames, 6 test frames each).
pub fn demo_walk(width: u32, height: u32, frames_scale: f64) -> WalkSpec {
    let scale = width as f64 / 320.0;
    let frames = |n: usize| ((n as f64 * frames_scale).round() as usize).max(2);
    let bushes = material("bushes", [0.12, 0.22, 0.08], [0.3, 0.42, 0.12], 0.4, Pattern::Noise, false);
    let scenes = vec![
        SceneSpec {
            name: "park".into(),
            path: material("gravel", [0.62, 0.56, 0.46], [0.85, 0.8, 0.7], 0.06, Pattern::Noise, true),
            left: bushes.clone(),
            right: material("water", [0.12, 0.2, 0.3], [0.2, 0.32, 0.42], 1.5, Pattern::Noise, false),
            path_half_width_m: 0.8,
            amplitude_m: 1.0,
            wavelength_m: 14.0,
            train_frames: frames(60),
            test_frames: frames(6),
            exposure: 1.0,
            noise: 0.02,
            sky: [0.75, 0.82, 0.9],
            seed: 11,
        },
        SceneSpec {
            name: "street".into(),
            path: material("brick road", [0.55, 0.22, 0.16], [0.8, 0.75, 0.7], 0.24, Pattern::Bricks, true),
            left: material("hedge", [0.1, 0.3, 0.1], [0.2, 0.45, 0.15], 0.25, Pattern::Noise, false),
            right: material("kerb rocks", [0.35, 0.35, 0.37], [0.6, 0.6, 0.62], 0.3, Pattern::Noise, false),
            path_half_width_m: 1.2,
            amplitude_m: 0.5,
            wavelength_m: 20.0,
            train_frames: frames(30),
            test_frames: frames(6),
            exposure: 0.9,
            noise: 0.025,
            sky: [0.7, 0.72, 0.75],
            seed: 23,
        },
        SceneSpec {
            name: "garden".into(),
            path: material("lawn", [0.22, 0.45, 0.12], [0.45, 0.6, 0.2], 0.05, Pattern::Noise, true),
            left: material("flower bed", [0.35, 0.2, 0.12], [0.8, 0.35, 0.5], 0.15, Pattern::Noise, false),
            right: material("mud", [0.3, 0.22, 0.14], [0.4, 0.3, 0.2], 0.8, Pattern::Noise, false),
            path_half_width_m: 1.5,
            amplitude_m: 1.2,
            wavelength_m: 16.0,
            train_frames: frames(45),
            test_frames: frames(6),
            exposure: 1.1,
            noise: 0.02,
            sky: [0.8, 0.85, 0.92],
            seed: 37,
        },
    ];
    WalkSpec {
        name: "demo".into(),
        camera: PinholeCamera {
            width,
            height,
            fx: 260.0 * scale,
            fy: 260.0 * scale,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
        },
        camera_pitch_deg: 20.0,
        step_m: 0.15,
        scenes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::Label;
    use imost_core::footprint::{FootprintParams, project_footprints};
    use imost_core::walk::Walk;

    #[test]
    fn footprints_of_the_writers_own_poses_land_on_traversable_ground() {
        let dir = tempfile::tempdir().unwrap();
        let spec = demo_walk(80, 60, 0.3);
        spec.render(dir.path()).unwrap();
        let walk = Walk::open(dir.path()).unwrap();
        let train: Vec<_> = walk.train_frames().collect();
        let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
        let params = FootprintParams { d_max_m: 3.0, footprint_width_m: walk.meta.footprint_width_m };
        let mut checked = 0;
        for (i, frame) in train.iter().enumerate() {
            let truth = walk.load_mask(frame).unwrap().unwrap();
            let prompts = project_footprints(
                &walk.meta.camera,
                &walk.meta.base_from_camera,
                &walk.meta.base_from_footprint,
                &poses,
                i,
                &params,
            );
            for p in &prompts.points {
                assert_eq!(truth.get(p.x as usize, p.y as usize), Label::Traversable, "frame {i} point {p:?}");
                checked += 1;
            }
        }
        assert!(checked > train.len(), "only {checked} footprint points checked");
        assert_eq!(walk.test_frames().count(), 3 * 2);
        assert_eq!(walk.scenes(), vec!["park", "street", "garden"]);
    }

    #[test]
    fn same_spec_gives_byte_identical_walks() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let spec = demo_walk(48, 36, 0.1);
        spec.render(a.path()).unwrap();
        spec.render(b.path()).unwrap();
        for name in ["walk.toml", "frames.csv", "images/000003.png", "masks/000003.png"] {
            assert_eq!(
                std::fs::read(a.path().join(name)).unwrap(),
                std::fs::read(b.path().join(name)).unwrap(),
                "{name}"
            );
        }
    }
}

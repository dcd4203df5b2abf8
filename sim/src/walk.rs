//! A whole walk: scenes in sequence, the robot's gait along each path, odometry with
//! optional drift, and the `imost-walk/1` folder written frame by frame.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use imost_core::geometry::PinholeCamera;
use imost_core::init::rng_for;
use imost_core::walk::{NewFrame, Split, WalkMeta, WalkWriter};
use imost_core::{Error, Pose, Result};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use crate::library::{Library, Material, MaterialSpec};
use crate::render::render_frame;
use crate::spec::{CameraSpec, OdometrySpec, SceneSpec, WalkFile};
use crate::world::World;

/// Scenes are laid out this far apart along x, so the trajectory jumps between them
/// (which ends the footprint look-ahead).
pub const SCENE_SPACING_M: f64 = 10_000.0;
/// Base height above the ground; the foot centre is this far below the base.
pub const BASE_HEIGHT_M: f64 = 0.45;
/// Stride length of the trot: the gait's period, metres.
const STRIDE_M: f64 = 0.6;
/// The name of the walk `name` rendered with the sensor noise of `sensor_seed`:
/// `<name>+sensor-<seed>`, or `name` itself for the walk's own noise (seed 0).
pub fn sensor_walk_name(name: &str, sensor_seed: u32) -> String {
    match sensor_seed {
        0 => name.to_owned(),
        seed => format!("{name}+sensor-{seed}"),
    }
}

/// How far apart two sensor seeds put a walk's frame seeds.
const SENSOR_SEED_STRIDE: u32 = 1_000_003;

/// A walk ready to render: resolved scenes with their frame counts.
#[derive(Debug, Clone)]
pub struct WalkPlan {
    pub name: String,
    pub seed: u32,
    pub camera: CameraSpec,
    pub odometry: OdometrySpec,
    /// Scenes with their train and test frame counts; a scene may come back (same name),
    /// usually with no test frames of its own at its return.
    pub scenes: Vec<(SceneSpec, usize, usize)>,
    /// Scenes rendered after the last one for probe frames only (split `probe`), with
    /// their frame counts: a scene again with things no train frame shows, or one never
    /// visited. Each probe frame is written with its mask of never-seen pixels.
    pub probes: Vec<(SceneSpec, usize)>,
    /// Materials of the walk's own, added to (or replacing) the built-in ones: a
    /// generated walk's palette (`family`).
    pub materials: BTreeMap<String, MaterialSpec>,
    /// Which realisation of the sensor noise the frames get (0: the walk's own). The
    /// world, the path and the poses stay; only each pixel's noise changes, so a figure
    /// can be measured over several renders of one walk (`imost sim --sensor-seed`).
    pub sensor_seed: u32,
}

impl WalkPlan {
    /// Resolves a walk file's scenes (`preset` or `file`, relative to `base_dir`).
    pub fn from_file(file: &WalkFile, base_dir: &Path) -> Result<Self> {
        let mut scenes = Vec::new();
        for (i, entry) in file.scenes.iter().enumerate() {
            let spec = match (&entry.preset, &entry.file) {
                (Some(name), None) => {
                    crate::preset(name).map_err(|m| Error::InvalidInput(format!("scenes[{i}]: {m}")))?
                }
                (None, Some(path)) => read_scene(&base_dir.join(path))?,
                _ => return Err(Error::InvalidInput(format!("scenes[{i}]: give exactly one of `preset` and `file`"))),
            };
            if entry.train_frames < 2 {
                return Err(Error::InvalidInput(format!(
                    "scenes[{i}].train_frames: at least 2 are needed, found {}",
                    entry.train_frames
                )));
            }
            scenes.push((spec, entry.train_frames, entry.test_frames));
        }
        if scenes.is_empty() {
            return Err(Error::InvalidInput("a walk needs at least one scene".into()));
        }
        Ok(Self {
            name: file.name.clone(),
            seed: file.seed,
            camera: file.camera.clone(),
            odometry: file.odometry.clone(),
            scenes,
            probes: Vec::new(),
            materials: BTreeMap::new(),
            sensor_seed: 0,
        })
    }

    /// Reads a walk file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let file: WalkFile =
            toml::from_str(&text).map_err(|e| Error::parse(path, None, None, e.to_string().trim_end()))?;
        Self::from_file(&file, path.parent().unwrap_or_else(|| Path::new(".")))
    }

    /// The same walk with the sensor noise of `sensor_seed` (see [`Self::sensor_seed`]),
    /// named `<name>+sensor-<seed>` unless the seed is 0, so its walk file says which.
    pub fn with_sensor_seed(mut self, sensor_seed: u32) -> Self {
        self.name = sensor_walk_name(&self.name, sensor_seed);
        self.sensor_seed = sensor_seed;
        self
    }

    /// The same walk at another resolution and with frame counts scaled (at least 2
    /// train frames per scene, and 1 test frame where it had any).
    pub fn scaled(mut self, width: u32, height: u32, frames_scale: f64) -> Self {
        self.camera = self.camera.resized(width, height);
        for (_, train, test) in &mut self.scenes {
            *train = ((*train as f64 * frames_scale).round() as usize).max(2);
            if *test > 0 {
                *test = ((*test as f64 * frames_scale).round() as usize).max(1);
            }
        }
        for (_, probe) in &mut self.probes {
            if *probe > 0 {
                *probe = ((*probe as f64 * frames_scale).round() as usize).max(1);
            }
        }
        self
    }

    /// The walk's `walk.toml` content.
    pub fn meta(&self) -> WalkMeta {
        let c = &self.camera;
        // Optical axes (x right, y down, z forward) on the base, pitched down.
        let optical = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.5, -0.5, 0.5, -0.5));
        let pitch = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), c.pitch_deg.to_radians());
        WalkMeta {
            name: self.name.clone(),
            camera: PinholeCamera { width: c.width, height: c.height, fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy },
            base_from_camera: Pose::from_parts(
                Translation3::new(c.mount_m[0], c.mount_m[1], c.mount_m[2]),
                pitch * optical,
            ),
            base_from_footprint: Pose::translation(0.0, 0.0, -BASE_HEIGHT_M),
            footprint_width_m: 0.3,
        }
    }

    /// Renders every frame and writes the walk to `out`, with `textures` (a fetched
    /// texture folder) added to the built-in materials when given.
    pub fn render(&self, out: &Path, textures: Option<&Path>) -> Result<WalkSummary> {
        let mut library = Library::builtin()?;
        if let Some(dir) = textures {
            library = library.with_texture_dir(dir)?;
        }
        if !self.materials.is_empty() {
            library = library.with_materials(&self.materials, &format!("walk `{}`", self.name))?;
        }
        let build = |spec: &SceneSpec| World::build(spec, &library).map_err(Error::InvalidInput);
        let worlds = self.scenes.iter().map(|(spec, _, _)| build(spec)).collect::<Result<Vec<_>>>()?;
        let probe_worlds = self.probes.iter().map(|(spec, _)| build(spec)).collect::<Result<Vec<_>>>()?;
        // Materials some train frame shows: a probe pixel of any other is never seen.
        let mut seen: BTreeSet<&str> = BTreeSet::new();
        let meta = self.meta();
        let mut writer = WalkWriter::create(out, &meta)?;
        let mut odometry = Odometry::new(&self.odometry, self.seed);
        // Each frame's noise comes from its seed; a sensor seed moves the whole walk's
        // seeds a million frames along, so two draws share no frame's noise (for seeds
        // below 4 295, before the product wraps, and walks under a million frames).
        let (mut time_s, mut frame_seed) = (0.0, self.sensor_seed.wrapping_mul(SENSOR_SEED_STRIDE));
        let mut summary = WalkSummary { root: out.to_owned(), train_frames: 0, test_frames: 0, probe_frames: 0 };
        for (index, (world, (_, train, test))) in worlds.iter().zip(&self.scenes).enumerate() {
            let offset = Pose::translation(index as f64 * SCENE_SPACING_M, 0.0, 0.0);
            let step = world.path.length() / *train as f64;
            let jpeg = Some(world.spec.lighting.jpeg_quality).filter(|q| *q > 0);
            let mut emit =
                |writer: &mut WalkWriter, scene_from_base: Pose, written: Pose, split: Split, time_s: f64| {
                    frame_seed += 1;
                    let frame =
                        render_frame(world, &meta.camera, &(scene_from_base * meta.base_from_camera), frame_seed);
                    if split == Split::Train {
                        // Neighbouring pixels mostly see the same material: look each run up once.
                        let mut previous: Option<&Material> = None;
                        for material in frame.sources.iter().flatten() {
                            if !previous.is_some_and(|p| std::ptr::eq(p, *material)) {
                                seen.insert(&material.name);
                                previous = Some(material);
                            }
                        }
                    }
                    writer.write(&NewFrame {
                        timestamp_s: time_s,
                        split,
                        scene: &world.spec.name,
                        world_from_base: written,
                        image: &frame.image,
                        mask: Some(&frame.mask),
                        novel: None,
                        jpeg_quality: jpeg,
                    })
                };
            odometry.start_scene();
            for k in 0..*train {
                let s = k as f64 * step;
                let truth = gait_pose(world, s, 0.0, 0.0);
                let written = odometry.observe(&(offset * truth));
                emit(&mut writer, truth, written, Split::Train, time_s)?;
                time_s += 0.1;
            }
            // The second pass: off the centre line and yawed, never on a train pose.
            for k in 0..*test {
                let pose = off_centre_pose(world, k, *test, 0.5);
                emit(&mut writer, pose, offset * pose, Split::Test, time_s)?;
                time_s += 0.1;
            }
            summary.train_frames += train;
            summary.test_frames += test;
            time_s += 5.0;
        }
        for (index, (world, (_, probes))) in probe_worlds.iter().zip(&self.probes).enumerate() {
            let offset = Pose::translation((self.scenes.len() + index) as f64 * SCENE_SPACING_M, 0.0, 0.0);
            let jpeg = Some(world.spec.lighting.jpeg_quality).filter(|q| *q > 0);
            for k in 0..*probes {
                let pose = off_centre_pose(world, k, *probes, 0.25);
                frame_seed += 1;
                let frame = render_frame(world, &meta.camera, &(pose * meta.base_from_camera), frame_seed);
                let novel: Vec<bool> =
                    frame.sources.iter().map(|m| m.is_some_and(|m| !seen.contains(m.name.as_str()))).collect();
                writer.write(&NewFrame {
                    timestamp_s: time_s,
                    split: Split::Probe,
                    scene: &world.spec.name,
                    world_from_base: offset * pose,
                    image: &frame.image,
                    mask: Some(&frame.mask),
                    novel: Some(&novel),
                    jpeg_quality: jpeg,
                })?;
                time_s += 0.1;
            }
            summary.probe_frames += probes;
            time_s += 5.0;
        }
        writer.finish()?;
        Ok(summary)
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct WalkSummary {
    pub root: PathBuf,
    pub train_frames: usize,
    pub test_frames: usize,
    pub probe_frames: usize,
}

fn read_scene(path: &Path) -> Result<SceneSpec> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    toml::from_str(&text).map_err(|e| Error::parse(path, None, None, e.to_string().trim_end()))
}

/// Pose `k` of `count` spread along the path (at `(k + phase) / count` of its length),
/// alternately 0.3 m left and right of the centre line and yawed towards it: the test
/// and probe passes, never on a train pose.
fn off_centre_pose(world: &World, k: usize, count: usize, phase: f64) -> Pose {
    let s = (k as f64 + phase) / count as f64 * world.path.length();
    let side = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
    gait_pose(world, s, 0.3 * side, 0.15 * side)
}

/// The true base pose (scene coordinates) at path length `s`, `lateral_m` off the
/// centre line and yawed by `yaw_offset`: a trot bobs the base twice per stride and
/// rocks it in pitch and roll.
fn gait_pose(world: &World, s: f64, lateral_m: f64, yaw_offset: f64) -> Pose {
    let ([x, y], heading) = world.path.at(s);
    let phase = s / STRIDE_M;
    let bob = 0.012 * (4.0 * PI * phase).sin();
    let pitch = 0.015 * (2.0 * PI * phase).cos();
    let roll = 0.02 * (2.0 * PI * phase).sin();
    Pose::from_parts(
        Translation3::new(x - heading.sin() * lateral_m, y + heading.cos() * lateral_m, BASE_HEIGHT_M + bob),
        UnitQuaternion::from_euler_angles(roll, pitch, heading + yaw_offset),
    )
}

/// Dead reckoning from the true motion, with drift and noise that accumulate.
struct Odometry {
    spec: OdometrySpec,
    rng: imost_core::init::SeededRng,
    last_truth: Option<Pose>,
    estimate: Pose,
}

impl Odometry {
    fn new(spec: &OdometrySpec, seed: u32) -> Self {
        Self {
            spec: spec.clone(),
            rng: rng_for(u64::from(seed), "sim.odometry"),
            last_truth: None,
            estimate: Pose::identity(),
        }
    }

    /// A new recording: odometry restarts from the truth.
    fn start_scene(&mut self) {
        self.last_truth = None;
    }

    fn observe(&mut self, truth: &Pose) -> Pose {
        let exact =
            self.spec.yaw_drift_deg_per_m == 0.0 && self.spec.yaw_noise_deg == 0.0 && self.spec.step_noise_m == 0.0;
        let Some(last) = self.last_truth.replace(*truth) else {
            self.estimate = *truth;
            return *truth;
        };
        if exact {
            self.estimate = *truth;
            return *truth;
        }
        let step = last.inverse() * truth;
        let length = step.translation.vector.norm();
        let yaw_error =
            (self.spec.yaw_drift_deg_per_m * length + self.spec.yaw_noise_deg * self.gaussian()).to_radians();
        let noise = Vector3::new(self.gaussian(), self.gaussian(), 0.0) * self.spec.step_noise_m;
        let perturbed = Pose::from_parts(
            Translation3::from(step.translation.vector + noise),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_error) * step.rotation,
        );
        self.estimate *= perturbed;
        self.estimate
    }

    /// A standard normal draw (Box–Muller).
    fn gaussian(&mut self) -> f64 {
        let u1: f64 = self.rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = self.rng.random_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::Label;
    use imost_core::footprint::{FootprintParams, project_footprints};
    use imost_core::walk::Walk;

    fn small(frames_scale: f64) -> WalkPlan {
        crate::builtin_walk("five-scenes").unwrap().scaled(96, 72, frames_scale)
    }

    #[test]
    fn footprints_of_the_writers_own_poses_land_on_traversable_ground() {
        let dir = tempfile::tempdir().unwrap();
        let summary = small(0.3).render(dir.path(), None).unwrap();
        let walk = Walk::open(dir.path()).unwrap();
        assert_eq!(walk.train_frames().count(), summary.train_frames);
        assert_eq!(walk.scenes(), vec!["park", "brick_road", "indoor", "street", "gravel_road"]);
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
                assert_eq!(
                    truth.get(p.x as usize, p.y as usize),
                    Label::Traversable,
                    "frame {i} ({}) point {p:?}",
                    frame.scene
                );
                checked += 1;
            }
        }
        assert!(checked > 2 * train.len(), "only {checked} footprint points checked over {} frames", train.len());
        // Every frame sees both traversable and non-traversable ground.
        for frame in walk.test_frames() {
            let truth = walk.load_mask(frame).unwrap().unwrap();
            assert!(truth.count(Label::Traversable) > 0 && truth.count(Label::NotTraversable) > 0, "{}", frame.scene);
        }
    }

    #[test]
    fn same_file_gives_byte_identical_walks() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let plan = small(0.02);
        plan.render(a.path(), None).unwrap();
        plan.render(b.path(), None).unwrap();
        let walk = Walk::open(a.path()).unwrap();
        let mut names = vec!["walk.toml".to_owned(), "frames.csv".to_owned()];
        for frame in &walk.frames {
            names.push(frame.image.display().to_string());
            names.extend(frame.mask.as_ref().map(|m| m.display().to_string()));
        }
        assert!(names.iter().any(|n| n.ends_with(".jpg")), "the street scene is JPEG");
        for name in names {
            assert_eq!(
                std::fs::read(a.path().join(&name)).unwrap(),
                std::fs::read(b.path().join(&name)).unwrap(),
                "{name}"
            );
        }
    }

    /// Another sensor seed redraws each pixel's noise and nothing else: the poses and
    /// every mask are byte for byte the walk's, each image differs from its twin by
    /// noise alone (a few grey levels on average, never a different picture).
    #[test]
    fn a_sensor_seed_redraws_the_noise_and_keeps_the_world() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let plan = small(0.02);
        plan.clone().with_sensor_seed(0).render(a.path(), None).unwrap();
        plan.with_sensor_seed(3).render(b.path(), None).unwrap();
        let (own, other) = (Walk::open(a.path()).unwrap(), Walk::open(b.path()).unwrap());
        assert_eq!((own.meta.name.as_str(), other.meta.name.as_str()), ("five-scenes", "five-scenes+sensor-3"));
        assert_eq!(
            std::fs::read(a.path().join("frames.csv")).unwrap(),
            std::fs::read(b.path().join("frames.csv")).unwrap()
        );
        for (p, q) in own.frames.iter().zip(&other.frames) {
            assert_eq!(own.load_mask(p).unwrap(), other.load_mask(q).unwrap(), "{}", p.image.display());
            let (x, y) = (own.load_image(p).unwrap(), other.load_image(q).unwrap());
            let gaps: Vec<f64> =
                x.as_raw().iter().zip(y.as_raw()).map(|(&u, &v)| (f64::from(u) - f64::from(v)).abs()).collect();
            let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
            let changed = gaps.iter().filter(|g| **g > 0.0).count() as f64 / gaps.len() as f64;
            // Uniform noise of ±0.015 on each: a mean gap of about 2.5 grey levels (JPEG
            // in the street scene adds its own), nothing near a different scene.
            assert!(
                changed > 0.5 && (0.3..6.0).contains(&mean),
                "{}: {changed} changed, mean gap {mean}",
                p.image.display()
            );
        }
    }

    /// Probe frames come after every scene from streams of their own: the train and test
    /// frames are byte for byte those of the walk without them. In a visited scene's
    /// probes every never-seen pixel is a new, non-traversable thing (the ground walked
    /// on was seen); the yard no train frame visits is never-seen ground too.
    #[test]
    fn probe_frames_leave_the_walk_alone_and_mark_only_what_no_train_frame_showed() {
        let plan = crate::builtin_walk("test-2").unwrap().scaled(64, 48, 0.05);
        let mut bare = plan.clone();
        bare.probes.clear();
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let summary = plan.render(a.path(), None).unwrap();
        bare.render(b.path(), None).unwrap();
        let (probed, plain) = (Walk::open(a.path()).unwrap(), Walk::open(b.path()).unwrap());
        assert_eq!(summary.probe_frames, probed.probe_frames().count());
        assert_eq!(probed.frames.len(), plain.frames.len() + summary.probe_frames);
        for (p, q) in probed.frames.iter().zip(&plain.frames) {
            assert_eq!(
                (p.split, &p.scene, p.world_from_base, p.novel.is_none()),
                (q.split, &q.scene, q.world_from_base, true)
            );
            assert_eq!(
                std::fs::read(a.path().join(&p.image)).unwrap(),
                std::fs::read(b.path().join(&q.image)).unwrap()
            );
        }
        let visited: Vec<String> = plain.scenes();
        let (mut novel_in_visited, mut novel_ground_in_yard) = (0, 0);
        for frame in probed.probe_frames() {
            let novel = probed.load_novel(frame).unwrap().expect("every probe frame has its mask");
            let truth = probed.load_mask(frame).unwrap().unwrap();
            let traversable_novel =
                novel.iter().zip(truth.labels()).filter(|(n, l)| **n && **l == Label::Traversable).count();
            if visited.contains(&frame.scene) {
                assert_eq!(traversable_novel, 0, "{}: the walked ground was seen", frame.scene);
                novel_in_visited += novel.iter().filter(|n| **n).count();
            } else {
                assert_eq!(frame.scene, "loading_yard");
                novel_ground_in_yard += traversable_novel;
            }
        }
        assert!(novel_in_visited > 0 && novel_ground_in_yard > 0, "{novel_in_visited} {novel_ground_in_yard}");
    }

    #[test]
    fn drifting_odometry_is_written_while_the_truth_renders() {
        let dir = tempfile::tempdir().unwrap();
        let mut plan = small(0.02);
        plan.odometry.yaw_drift_deg_per_m = 2.0;
        plan.render(dir.path(), None).unwrap();
        let drifted = Walk::open(dir.path()).unwrap();
        let exact_dir = tempfile::tempdir().unwrap();
        small(0.02).render(exact_dir.path(), None).unwrap();
        let exact = Walk::open(exact_dir.path()).unwrap();
        let (a, b) = (drifted.frames[4].world_from_base, exact.frames[4].world_from_base);
        assert!((a.translation.vector - b.translation.vector).norm() > 1e-3, "the pose drifted");
        // The first frame of a scene restarts from the truth, and the images are the same.
        assert_eq!(drifted.frames[0].world_from_base, exact.frames[0].world_from_base);
        assert_eq!(
            std::fs::read(dir.path().join("images/000004.png")).unwrap(),
            std::fs::read(exact_dir.path().join("images/000004.png")).unwrap()
        );
    }

    #[test]
    fn presets_parse_and_bad_walk_files_are_refused() {
        for (name, _) in crate::PRESETS {
            let spec = crate::preset(name).unwrap();
            World::build(&spec, &Library::builtin().unwrap()).unwrap();
        }
        assert!(crate::preset("moon").unwrap_err().contains("presets: indoor"));
        let file: WalkFile =
            toml::from_str("name = \"x\"\n[[scenes]]\npreset = \"park\"\ntrain_frames = 1\ntest_frames = 1\n").unwrap();
        assert!(WalkPlan::from_file(&file, Path::new(".")).unwrap_err().to_string().contains("train_frames"));
    }
}

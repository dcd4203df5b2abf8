//! Walk families: walks generated from a family name and a seed (`validation-3`,
//! `test-0`), so that defaults are chosen on one family and figures reported on another
//! that no choice looked at.
//!
//! A walk draws 4–6 scenes from the scene generators ([`SCENE_KINDS`]) and randomises
//! their layouts, materials' colours, lighting and sensor noise, the camera's height,
//! tilt and focal length, and the odometry's drift. Every generator builds in the cases
//! a real robot meets and a single tuned walk hides: two or more traversable materials
//! interleaved on the walked line, traversable ground far beyond the footprints'
//! look-ahead, non-traversable surfaces made of the same texture as a traversable one
//! (a hedge of the lawn, stones beside gravel, a cabinet of the floor's wood), and cast
//! shadows. Every third walk (seeds 0, 3, 6, …) returns to its first scene at the end, at
//! dusk, the test of forgetting. Ground truth stays exact: it is the material's.
//!
//! The families are disjoint: each draws from its own random stream, and each gives
//! every material role its own texture (`Palette`), so no texture-to-material pairing
//! of the test family was seen while choosing on the validation family.
//!
//! Every walk also gets probe frames, rendered after its last scene from a stream of their
//! own (so the train and test frames are those of a walk without them): each visited
//! scene again with things no generator puts in a train scene (crates, containers,
//! people, a spill of a colour never seen: `NOVEL_ROLES`), and a loading yard no train
//! frame visits. The walk marks, per probe pixel, whether any train frame showed its
//! material: the test of "unknown is not traversable" (issue 18).

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::Path;

use imost_core::init::{SeededRng, rng_for};
use imost_core::{Error, Result};
use rand::Rng;
use rand::seq::SliceRandom;

use crate::library::MaterialSpec;
use crate::path::PathCurve;
use crate::spec::{
    BoxSpec, BushSpec, CameraSpec, Lighting, OdometrySpec, PersonSpec, RegionSpec, SceneSpec, ShadowSpec, Shape, Side,
};
use crate::walk::WalkPlan;

/// The families: `validation` for choosing, `test` for reporting.
pub const FAMILIES: [&str; 2] = ["validation", "test"];

/// The scene generators.
pub const SCENE_KINDS: [&str; 6] =
    ["lawn_path", "checker_plaza", "rugs_on_planks", "gravel_patches", "road_verge", "forest_trail"];

/// Test frames per scene visit (the return visit has none: its scene's test frames are
/// those of the first visit).
const TEST_FRAMES: usize = 24;
/// Probe frames per visited scene, and in the unvisited yard.
const PROBE_FRAMES: usize = 16;
const YARD_PROBE_FRAMES: usize = 24;

/// Which textures a family's walks are made of.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum TextureSet {
    /// The shipped photographs and procedural patterns (nothing to fetch).
    #[default]
    Builtin,
    /// The fetched photographs (`cargo xtask fetch-textures`) wherever [`FETCHED`] has one
    /// for a role, the built-in ones elsewhere; render with that folder (`--textures`).
    Fetched,
}

/// The fetched textures (Debian's extremetuxracer-data) each family gives a role in the
/// [`TextureSet::Fetched`] set: (role, validation, test). The families stay disjoint, and
/// each look-alike keeps its twin's texture. Roles not listed keep their built-in one.
pub const FETCHED: [(&str, &str, &str); 12] = [
    ("lawn", "grass01", "grass02"),
    ("hedge", "grass01", "grass02"),
    ("pebbles", "pebbles01", "pebbles04"),
    ("stones", "pebbles01", "pebbles04"),
    ("paving", "pave01", "pave02"),
    ("rim", "rock01", "rock02"),
    ("floor", "floor01", "floor02"),
    ("cabinet", "floor01", "floor02"),
    ("wall", "rock03", "rock04"),
    ("trail", "dirt01", "sand01"),
    ("mud", "dirt01", "sand01"),
    ("bank", "mud01", "rock05"),
];

/// Checks that `dir` holds every texture of [`FETCHED`], so that a walk made of the
/// fetched set renders; the error names the first one missing.
pub fn check_fetched_textures(dir: &Path) -> Result<()> {
    for (_, validation, test) in FETCHED {
        for name in [validation, test] {
            let file = dir.join(format!("{name}.png"));
            if !file.is_file() {
                return Err(Error::InvalidInput(format!(
                    "{} has no {name}.png, which the families' fetched texture set uses; fetch the set with \
                     `cargo xtask fetch-textures` and give its folder (textures-fetched/etr)",
                    dir.display()
                )));
            }
        }
    }
    Ok(())
}

/// The walk `name` when it names a family member (`validation-3`), else `None`.
pub fn family_walk_by_name(name: &str) -> Option<Result<WalkPlan>> {
    family_walk_by_name_with(name, TextureSet::Builtin)
}

/// [`family_walk_by_name`] made of `textures`.
pub fn family_walk_by_name_with(name: &str, textures: TextureSet) -> Option<Result<WalkPlan>> {
    let (family, seed) = name.rsplit_once('-')?;
    if !FAMILIES.contains(&family) {
        return None;
    }
    Some(match seed.parse::<u32>() {
        Ok(seed) => family_walk_with(family, seed, textures),
        Err(_) => Err(Error::InvalidInput(format!("walk `{name}`: the seed after `{family}-` must be a whole number"))),
    })
}

/// Walk `seed` of `family`, of the built-in textures.
pub fn family_walk(family: &str, seed: u32) -> Result<WalkPlan> {
    family_walk_with(family, seed, TextureSet::Builtin)
}

/// Walk `seed` of `family`, made of `textures`. The texture set draws no random number:
/// the walks of both sets share their layouts, colours, cameras and odometry.
pub fn family_walk_with(family: &str, seed: u32, textures: TextureSet) -> Result<WalkPlan> {
    let palette = match family {
        "validation" => Palette { family: Family::Validation, textures },
        "test" => Palette { family: Family::Test, textures },
        _ => {
            return Err(Error::InvalidInput(format!(
                "unknown walk family `{family}`; families: {}",
                FAMILIES.join(", ")
            )));
        }
    };
    let mut rng = rng_for(u64::from(seed), &format!("sim.family.{family}"));
    let mut materials = palette.materials(&ROLES, &mut rng);
    let count = rng.random_range(4..=6);
    let mut kinds = SCENE_KINDS.to_vec();
    kinds.shuffle(&mut rng);
    let mut scenes = Vec::new();
    for kind in &kinds[..count] {
        let spec = generate_scene(kind, &mut rng);
        scenes.push((spec, rng.random_range(100..=250), TEST_FRAMES));
    }
    if seed.is_multiple_of(3) {
        let (first, train, _) = scenes[0].clone();
        scenes.push((at_dusk(first), train / 2, 0));
    }
    let fx = rng.random_range(250.0..340.0);
    let camera = CameraSpec {
        fx,
        fy: fx,
        pitch_deg: rng.random_range(8.0..16.0),
        mount_m: [rng.random_range(0.25..0.4), 0.0, rng.random_range(-0.05..0.2)],
        ..CameraSpec::default()
    };
    let odometry = OdometrySpec {
        yaw_drift_deg_per_m: if rng.random_bool(0.5) { rng.random_range(0.0..0.4) } else { 0.0 },
        yaw_noise_deg: 0.0,
        step_noise_m: rng.random_range(0.0..0.002),
    };
    let mut probe_rng = rng_for(u64::from(seed), &format!("sim.family.{family}.probes"));
    materials.extend(palette.materials(&NOVEL_ROLES, &mut probe_rng));
    let mut probes: Vec<(SceneSpec, usize)> = Vec::new();
    for (spec, _, test) in &scenes {
        if *test > 0 {
            let look_alike = look_alike_of(spec, &mut materials, &mut probe_rng);
            probes.push((with_novel_things(spec.clone(), look_alike.as_deref(), &mut probe_rng), PROBE_FRAMES));
        }
    }
    probes.push((loading_yard(&mut probe_rng), YARD_PROBE_FRAMES));
    Ok(WalkPlan { name: format!("{family}-{seed}"), seed, camera, odometry, scenes, probes, materials, sensor_seed: 0 })
}

/// The same scene in evening light: darker, warmer, noisier.
fn at_dusk(mut scene: SceneSpec) -> SceneSpec {
    let l = &mut scene.lighting;
    l.exposure *= 0.65;
    l.white_balance = [l.white_balance[0] * 1.08, l.white_balance[1] * 0.98, l.white_balance[2] * 0.85];
    l.noise *= 1.5;
    scene.sky = scene.sky.map(|c| c * 0.7);
    scene
}

/// A material role: ground truth and base colours, and the texture and scale each family
/// gives it.
struct Role {
    name: &'static str,
    traversable: bool,
    dark: [f32; 3],
    light: [f32; 3],
    validation: (&'static str, f64),
    test: (&'static str, f64),
}

/// Every role a generator may use. The look-alikes share their traversable twin's
/// texture within a family (hedge–lawn, stones–pebbles, cabinet–floor, mud–trail).
const ROLES: [Role; 18] = [
    role("lawn", true, [0.10, 0.22, 0.05], [0.45, 0.62, 0.22], ("grass", 0.8), ("blades", 0.6)),
    role("hedge", false, [0.07, 0.18, 0.04], [0.38, 0.55, 0.18], ("grass", 0.7), ("blades", 0.5)),
    role("pebbles", true, [0.30, 0.28, 0.25], [0.80, 0.76, 0.68], ("gravel", 0.9), ("cobbles", 0.8)),
    role("stones", false, [0.22, 0.22, 0.22], [0.66, 0.64, 0.60], ("gravel", 2.6), ("cobbles", 2.4)),
    role("paving", true, [0.25, 0.25, 0.27], [0.80, 0.78, 0.72], ("checker", 2.0), ("checker_grout", 1.6)),
    role("rim", false, [0.55, 0.54, 0.52], [0.85, 0.84, 0.80], ("noise_fine", 1.0), ("tiles", 1.0)),
    role("floor", true, [0.35, 0.22, 0.12], [0.75, 0.58, 0.38], ("planks", 1.8), ("tiles", 1.4)),
    role("rug", true, [0.10, 0.15, 0.35], [0.35, 0.42, 0.72], ("carpet", 0.5), ("noise_fine", 0.4)),
    role("cabinet", false, [0.30, 0.19, 0.10], [0.68, 0.52, 0.34], ("planks", 1.2), ("tiles", 1.0)),
    role("road", true, [0.16, 0.16, 0.17], [0.42, 0.42, 0.43], ("noise_fine", 2.0), ("gravel", 3.0)),
    role("sidewalk", true, [0.45, 0.42, 0.40], [0.80, 0.76, 0.70], ("tiles", 1.6), ("brick", 1.2)),
    role("wall", false, [0.35, 0.18, 0.12], [0.80, 0.55, 0.45], ("brick", 1.5), ("noise_coarse", 3.0)),
    role("trail", true, [0.30, 0.22, 0.14], [0.58, 0.46, 0.32], ("noise_coarse", 1.5), ("gravel", 1.2)),
    role("leaf_litter", true, [0.30, 0.18, 0.06], [0.72, 0.46, 0.16], ("leaves", 0.8), ("carpet", 0.9)),
    role("mud", false, [0.20, 0.14, 0.08], [0.44, 0.34, 0.22], ("noise_coarse", 2.0), ("gravel", 1.6)),
    role("undergrowth", false, [0.04, 0.13, 0.04], [0.24, 0.40, 0.12], ("carpet", 0.7), ("leaves", 0.6)),
    role("pond", false, [0.08, 0.16, 0.24], [0.30, 0.42, 0.52], ("ripples", 3.0), ("noise_coarse", 4.0)),
    role("bank", false, [0.18, 0.13, 0.08], [0.40, 0.31, 0.20], ("noise_coarse", 1.0), ("noise_fine", 1.0)),
];

/// Materials only probe frames show: obstacles, people and ground never met in a train
/// scene, in colours no train role has (saturated orange, red, teal), and the yard's
/// concrete.
const NOVEL_ROLES: [Role; 7] = [
    role("crate", false, [0.55, 0.25, 0.02], [0.95, 0.55, 0.10], ("planks", 0.7), ("noise_fine", 0.6)),
    role("container", false, [0.45, 0.04, 0.04], [0.85, 0.15, 0.12], ("tiles", 2.5), ("checker", 2.0)),
    role("spill", false, [0.00, 0.30, 0.32], [0.10, 0.70, 0.72], ("ripples", 1.5), ("noise_coarse", 1.2)),
    role("shirt", false, [0.50, 0.02, 0.30], [0.90, 0.20, 0.60], ("carpet", 0.3), ("noise_fine", 0.3)),
    role("trousers", false, [0.02, 0.05, 0.30], [0.15, 0.25, 0.70], ("noise_fine", 0.3), ("carpet", 0.3)),
    role("skin", false, [0.55, 0.38, 0.28], [0.90, 0.70, 0.58], ("noise_coarse", 0.2), ("leaves", 0.2)),
    role("yard", true, [0.50, 0.48, 0.30], [0.85, 0.82, 0.55], ("checker_grout", 3.0), ("planks", 3.0)),
];

const fn role(
    name: &'static str,
    traversable: bool,
    dark: [f32; 3],
    light: [f32; 3],
    validation: (&'static str, f64),
    test: (&'static str, f64),
) -> Role {
    Role { name, traversable, dark, light, validation, test }
}

/// Which of a role's two textures a family uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Family {
    Validation,
    Test,
}

/// A family's textures: its own side of each role, from `textures`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Palette {
    family: Family,
    textures: TextureSet,
}

impl Palette {
    /// The texture and scale this palette gives `role`.
    fn texture(self, role: &Role) -> (&'static str, f64) {
        let (builtin, scale_m) = match self.family {
            Family::Validation => role.validation,
            Family::Test => role.test,
        };
        let fetched =
            FETCHED.iter().find(|(name, _, _)| *name == role.name).filter(|_| self.textures == TextureSet::Fetched);
        match (fetched, self.family) {
            (Some((_, validation, _)), Family::Validation) => (validation, scale_m),
            (Some((_, _, test)), Family::Test) => (test, scale_m),
            (None, _) => (builtin, scale_m),
        }
    }

    /// Every role of `roles` as a material of this family, its colours varied per walk
    /// (brightness ±15 %, each channel ±7 %).
    fn materials(self, roles: &[Role], rng: &mut SeededRng) -> BTreeMap<String, MaterialSpec> {
        roles
            .iter()
            .map(|role| {
                let (texture, scale_m) = self.texture(role);
                let brightness: f32 = rng.random_range(0.85..1.15);
                let tint: [f32; 3] = std::array::from_fn(|_| rng.random_range(0.93..1.07));
                let vary = |c: [f32; 3]| std::array::from_fn(|i| (c[i] * brightness * tint[i]).clamp(0.0, 1.0));
                let spec = MaterialSpec {
                    texture: texture.to_owned(),
                    dark: vary(role.dark),
                    light: vary(role.light),
                    scale_m: scale_m * rng.random_range(0.85..1.15),
                    traversable: role.traversable,
                };
                (role.name.to_owned(), spec)
            })
            .collect()
    }
}

/// The texture `family` gives material `name` in `textures` (for the disjointness test
/// and reports).
pub fn texture_of(family: &str, name: &str, textures: TextureSet) -> Option<&'static str> {
    let role = ROLES.iter().chain(&NOVEL_ROLES).find(|r| r.name == name)?;
    let family = match family {
        "validation" => Family::Validation,
        "test" => Family::Test,
        _ => return None,
    };
    Some(Palette { family, textures }.texture(role).0)
}

/// Where a generator puts things: the walked path and the scene's sun.
struct Layout {
    path: PathCurve,
    /// Ground offset of a shadow per metre of height.
    shadow_per_m: [f64; 2],
}

impl Layout {
    fn new(waypoints: &[[f64; 2]], rng: &mut SeededRng) -> Self {
        let path = PathCurve::new(waypoints).unwrap_or_else(|_| unreachable!("generated waypoints are distinct"));
        let azimuth = rng.random_range(0.0..2.0 * PI);
        let elevation: f64 = rng.random_range(35f64..60.0).to_radians();
        let reach = 1.0 / elevation.tan();
        Self { path, shadow_per_m: [azimuth.cos() * reach, azimuth.sin() * reach] }
    }

    /// The ground point `lateral_m` to the left of the path at length `s`, and the heading.
    fn beside(&self, s: f64, lateral_m: f64) -> ([f64; 2], f64) {
        let (p, yaw) = self.path.at(s);
        ([p[0] - yaw.sin() * lateral_m, p[1] + yaw.cos() * lateral_m], yaw)
    }

    fn length(&self) -> f64 {
        self.path.length()
    }

    /// A box `size_m` whose centre is `lateral_m` beside the path at `s`, aligned with it,
    /// and the shadow it casts.
    fn aligned_box(&self, material: &str, s: f64, lateral_m: f64, size_m: [f64; 3]) -> (BoxSpec, ShadowSpec) {
        let (centre, yaw) = self.beside(s, lateral_m);
        let spec = BoxSpec { material: material.into(), centre, size_m, yaw_deg: yaw.to_degrees() };
        let shadow = self.box_shadow(&spec);
        (spec, shadow)
    }

    /// The ground a box darkens: the hull of its footprint and the footprint moved away
    /// from the sun by its height.
    fn box_shadow(&self, b: &BoxSpec) -> ShadowSpec {
        let (c, s) = (b.yaw_deg.to_radians().cos(), b.yaw_deg.to_radians().sin());
        let (hl, hw) = (0.5 * b.size_m[0], 0.5 * b.size_m[1]);
        let shift = self.shadow_per_m.map(|d| d * b.size_m[2]);
        let mut points = Vec::new();
        for (a, w) in [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)] {
            let corner = [b.centre[0] + c * a - s * w, b.centre[1] + s * a + c * w];
            points.push(corner);
            points.push([corner[0] + shift[0], corner[1] + shift[1]]);
        }
        ShadowSpec { darkness: 0.45, shape: Shape::Polygon { points: convex_hull(points) } }
    }

    /// A rectangle `length_m` × `width_m` centred `lateral_m` beside the path at `s`.
    fn rectangle(&self, s: f64, lateral_m: f64, length_m: f64, width_m: f64) -> Shape {
        let (centre, yaw) = self.beside(s, lateral_m);
        let (c, sn) = (yaw.cos(), yaw.sin());
        let (hl, hw) = (0.5 * length_m, 0.5 * width_m);
        let points = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]
            .map(|(a, w)| [centre[0] + c * a - sn * w, centre[1] + sn * a + c * w])
            .to_vec();
        Shape::Polygon { points }
    }

    fn circle(&self, s: f64, lateral_m: f64, radius_m: f64) -> Shape {
        Shape::Circle { centre: self.beside(s, lateral_m).0, radius_m }
    }
}

/// The convex hull, counter-clockwise (Andrew's monotone chain).
fn convex_hull(mut points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let ordered: Vec<[f64; 2]> = if pass == 0 { points.clone() } else { points.iter().rev().copied().collect() };
        for p in ordered {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// A gently winding path of about `length_m`, waypoints every quarter, `wiggle_m` of
/// lateral freedom.
fn waypoints(rng: &mut SeededRng, length_m: f64, wiggle_m: f64) -> Vec<[f64; 2]> {
    (0..5)
        .map(|k| [k as f64 * length_m / 4.0, if k == 0 { 0.0 } else { rng.random_range(-wiggle_m..wiggle_m) }])
        .collect()
}

/// Outdoor light of a random day.
fn daylight(rng: &mut SeededRng) -> Lighting {
    Lighting {
        exposure: rng.random_range(0.85..1.15),
        white_balance: std::array::from_fn(|_| rng.random_range(0.92..1.08)),
        shading: rng.random_range(0.1..0.3),
        noise: rng.random_range(0.01..0.03),
        jpeg_quality: if rng.random_bool(0.3) { rng.random_range(80..=92) } else { 0 },
        haze_m: rng.random_range(80.0..200.0),
    }
}

/// Intervals of `[0, length]` alternating on and off, `pieces` of each, starting on.
fn alternating(rng: &mut SeededRng, length: f64, pieces: usize) -> Vec<[f64; 2]> {
    let unit = length / (2 * pieces) as f64;
    (0..pieces)
        .map(|k| {
            let from = (2 * k) as f64 * unit + rng.random_range(-0.2..0.2) * unit;
            let to = (2 * k + 1) as f64 * unit + rng.random_range(-0.2..0.2) * unit;
            [from.max(0.0), to]
        })
        .collect()
}

/// A never-seen, non-traversable ground material for `scene` that looks like the
/// ground it walks on: the walked material's texture in colours shifted by 25–40 % in
/// one of three directions (a painted no-go zone, a tarp, a puddle on it), added to
/// `materials`; its name, or `None` when nothing is walked.
fn look_alike_of(
    scene: &SceneSpec,
    materials: &mut BTreeMap<String, MaterialSpec>,
    rng: &mut SeededRng,
) -> Option<String> {
    let traversable = |name: &str| materials.get(name).is_some_and(|m| m.traversable);
    let walked = if traversable(&scene.ground) {
        scene.ground.clone()
    } else {
        scene
            .regions
            .iter()
            .find(|r| matches!(r.shape, Shape::Path { .. }) && traversable(&r.material))?
            .material
            .clone()
    };
    let twin = materials.get(&walked)?.clone();
    let strength: f32 = rng.random_range(0.25..0.4);
    let direction: [f32; 3] = [[1.0, -0.6, -0.6], [-0.6, -0.3, 1.0], [-0.8, 0.6, -0.8]][rng.random_range(0..3)];
    let shift = |c: [f32; 3]| std::array::from_fn(|i| (c[i] * (1.0 + strength * direction[i])).clamp(0.0, 1.0));
    let name = format!("{}_look_alike", scene.name);
    let spec = MaterialSpec {
        texture: twin.texture.clone(),
        dark: shift(twin.dark),
        light: shift(twin.light),
        scale_m: twin.scale_m,
        traversable: false,
    };
    materials.insert(name.clone(), spec);
    Some(name)
}

/// `scene` with never-seen things every few metres along its path, within 2.5 m of it:
/// crates, people, spills, containers and patches of `look_alike` in turn, so that every
/// probe pose, wherever it lies, has one a few metres ahead.
fn with_novel_things(mut scene: SceneSpec, look_alike: Option<&str>, rng: &mut SeededRng) -> SceneSpec {
    let layout = Layout::new(&scene.waypoints, rng);
    let mut s = rng.random_range(2.0..4.0);
    let mut turn = 0;
    while s < layout.length() - 1.0 {
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        match (turn % 5, look_alike) {
            (4, Some(material)) => {
                let (length, width) = (rng.random_range(1.2..2.5), rng.random_range(1.0..2.0));
                scene.regions.push(RegionSpec {
                    material: material.to_owned(),
                    shape: layout.rectangle(s, side * rng.random_range(0.0..0.8), length, width),
                });
            }
            (0, _) => {
                let edge = rng.random_range(0.5..0.9);
                stand(&mut scene, layout.aligned_box("crate", s, side * rng.random_range(0.0..1.0), [edge; 3]));
            }
            (1, _) => scene.people.push(person(&layout, s, side * rng.random_range(0.3..1.3), rng)),
            (2, _) => {
                let radius = rng.random_range(0.5..0.9);
                scene.regions.push(RegionSpec {
                    material: "spill".into(),
                    shape: layout.circle(s, side * rng.random_range(0.0..0.8), radius),
                });
            }
            _ => {
                let size = [rng.random_range(2.0..3.0), 1.2, rng.random_range(1.0..1.5)];
                stand(&mut scene, layout.aligned_box("container", s, side * rng.random_range(1.5..2.2), size));
            }
        }
        turn += 1;
        s += rng.random_range(2.5..4.0);
    }
    scene
}

/// A person standing `lateral_m` beside the path at `s`.
fn person(layout: &Layout, s: f64, lateral_m: f64, rng: &mut SeededRng) -> PersonSpec {
    PersonSpec {
        centre: layout.beside(s, lateral_m).0,
        height_m: rng.random_range(1.55..1.9),
        shirt: "shirt".into(),
        trousers: "trousers".into(),
        skin: "skin".into(),
    }
}

/// The scene no train frame visits: a loading yard of concrete between rows of
/// containers, crates and people on it, spills, and buildings behind.
fn loading_yard(rng: &mut SeededRng) -> SceneSpec {
    let mut scene = generate_scene_base("loading_yard", rng);
    scene.waypoints = waypoints(rng, 40.0, 2.0);
    let layout = Layout::new(&scene.waypoints, rng);
    scene.ground = "yard".into();
    let mut s = 0.0;
    while s < layout.length() {
        for side in [1.0, -1.0] {
            let size = [rng.random_range(5.0..6.5), 2.4, 2.6];
            stand(&mut scene, layout.aligned_box("container", s + 3.0, side * rng.random_range(4.0..5.5), size));
        }
        s += 7.0;
    }
    for k in 0..8 {
        let at = 3.0 + k as f64 * 4.5 + rng.random_range(0.0..1.5);
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        match k % 3 {
            0 => stand(&mut scene, layout.aligned_box("crate", at, side * rng.random_range(0.5..2.5), [0.8; 3])),
            1 => scene.people.push(person(&layout, at, side * rng.random_range(0.4..2.5), rng)),
            _ => scene.regions.push(RegionSpec {
                material: "spill".into(),
                shape: layout.circle(at, side * rng.random_range(0.0..1.5), rng.random_range(0.6..1.1)),
            }),
        }
    }
    for k in 0..3 {
        let side = if k % 2 == 0 { 1.0 } else { -1.0 };
        let size = [10.0, 6.0, rng.random_range(6.0..10.0)];
        stand(&mut scene, layout.aligned_box("wall", 6.0 + k as f64 * 14.0, side * 14.0, size));
    }
    scene
}

/// Puts a box and its shadow into `scene`.
fn stand(scene: &mut SceneSpec, (b, shadow): (BoxSpec, ShadowSpec)) {
    scene.boxes.push(b);
    scene.shadows.push(shadow);
}

/// An empty scene named `kind` in a random day's light.
fn generate_scene_base(kind: &str, rng: &mut SeededRng) -> SceneSpec {
    let seed = rng.random_range(1..1_000_000);
    SceneSpec {
        name: kind.to_owned(),
        ground: String::new(),
        sky: [0.74, 0.82, 0.92].map(|c: f32| c * rng.random_range(0.9..1.05)),
        waypoints: Vec::new(),
        lighting: daylight(rng),
        regions: Vec::new(),
        boxes: Vec::new(),
        bushes: Vec::new(),
        people: Vec::new(),
        shadows: Vec::new(),
        seed,
    }
}

/// One scene of kind `kind`.
fn generate_scene(kind: &str, rng: &mut SeededRng) -> SceneSpec {
    let mut scene = generate_scene_base(kind, rng);
    let seed = scene.seed;
    let region = |material: &str, shape: Shape| RegionSpec { material: material.into(), shape };
    let shadow = |darkness: f32, shape: Shape| ShadowSpec { darkness, shape };
    match kind {
        // A lawn crossed by a pebble path the robot walks on and off; a branch of the same
        // path far to one side; hedges of the lawn's own texture.
        "lawn_path" => {
            scene.waypoints = waypoints(rng, 45.0, 3.0);
            let layout = Layout::new(&scene.waypoints, rng);
            scene.ground = "lawn".into();
            let width_m = rng.random_range(1.2..2.0);
            let pieces = rng.random_range(2..=3);
            for along in alternating(rng, layout.length(), pieces) {
                scene.regions.push(region("pebbles", Shape::Path { width_m, along_m: Some(along) }));
            }
            let s = rng.random_range(10.0..30.0);
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            scene.regions.push(region("pebbles", layout.rectangle(s, side * 12.0, width_m, 20.0)));
            for k in 0..rng.random_range(2..=4) {
                let s = 6.0 + k as f64 * 10.0 + rng.random_range(0.0..4.0);
                let lateral = -side * rng.random_range(2.2..4.0);
                let size = [rng.random_range(3.0..6.0), 0.8, rng.random_range(0.8..1.4)];
                stand(&mut scene, layout.aligned_box("hedge", s, lateral, size));
            }
            scene.bushes.push(BushSpec {
                material: "foliage".into(),
                count: 12,
                lateral_m: [4.0, 10.0],
                radius_m: [0.3, 0.7],
                seed: seed % 1000,
            });
        }
        // A plaza paved in a checkerboard of two tones, lawn beds (one crossed), a fountain
        // with a stone rim, box hedges of the lawn's texture and buildings that shade it.
        "checker_plaza" => {
            scene.waypoints = waypoints(rng, 42.0, 2.5);
            let layout = Layout::new(&scene.waypoints, rng);
            scene.ground = "paving".into();
            let crossed = rng.random_range(8.0..30.0);
            scene.regions.push(region("lawn", layout.rectangle(crossed, 0.0, rng.random_range(3.0..5.0), 6.0)));
            for _ in 0..3 {
                let (s, lateral) = (rng.random_range(0.0..42.0), rng.random_range(3.5..8.0));
                scene.regions.push(region("lawn", layout.circle(s, lateral, rng.random_range(1.0..2.0))));
            }
            let (s, lateral, radius) = (rng.random_range(10.0..35.0), -rng.random_range(5.0..7.0), 2.0);
            scene.regions.push(region("rim", layout.circle(s, lateral, radius + 0.4)));
            scene.regions.push(region("pond", layout.circle(s, lateral, radius)));
            for _ in 0..rng.random_range(3..=6) {
                let s = rng.random_range(0.0..42.0);
                let lateral = rng.random_range(2.0..5.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                stand(&mut scene, layout.aligned_box("hedge", s, lateral, [1.0, 1.0, 0.6]));
            }
            for k in 0..4 {
                let side = if k % 2 == 0 { 1.0 } else { -1.0 };
                stand(
                    &mut scene,
                    layout.aligned_box(
                        "wall",
                        5.0 + k as f64 * 10.0,
                        side * 14.0,
                        [9.0, 6.0, rng.random_range(6.0..12.0)],
                    ),
                );
            }
        }
        // A room of wooden (or tiled) floor with rugs the robot walks over, walls, and a
        // cabinet of the floor's own material.
        "rugs_on_planks" => {
            scene.waypoints = waypoints(rng, 30.0, 0.8);
            let layout = Layout::new(&scene.waypoints, rng);
            scene.ground = "floor".into();
            scene.sky = [0.85, 0.84, 0.80].map(|c: f32| c * rng.random_range(0.85..1.0));
            scene.lighting.haze_m = 1000.0;
            scene.lighting.jpeg_quality = 0;
            for k in 0..rng.random_range(3..=4) {
                let s = 4.0 + k as f64 * 7.0 + rng.random_range(0.0..2.0);
                let (length, width) = (rng.random_range(2.0..4.0), rng.random_range(1.5..2.6));
                scene.regions.push(region("rug", layout.rectangle(s, rng.random_range(-0.3..0.3), length, width)));
            }
            let half_room = rng.random_range(1.8..2.6);
            let mut s = 0.0;
            while s < layout.length() {
                for side in [1.0, -1.0] {
                    scene.boxes.push(layout.aligned_box("wall", s + 1.5, side * (half_room + 0.1), [3.1, 0.2, 2.6]).0);
                }
                s += 3.0;
            }
            for _ in 0..rng.random_range(2..=3) {
                let s = rng.random_range(3.0..27.0);
                let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let (cabinet, cast) = layout.aligned_box("cabinet", s, side * (half_room - 0.4), [1.2, 0.6, 1.0]);
                scene.boxes.push(cabinet);
                scene.shadows.push(ShadowSpec { darkness: 0.3, ..cast });
            }
        }
        // A lawn with gravel patches on and beside the path, stones of the gravel's
        // texture beside them, a pond with a muddy bank, trees' shade.
        "gravel_patches" => {
            scene.waypoints = waypoints(rng, 45.0, 3.0);
            let layout = Layout::new(&scene.waypoints, rng);
            scene.ground = "lawn".into();
            for k in 0..rng.random_range(4..=6) {
                let s = 4.0 + k as f64 * 7.0 + rng.random_range(0.0..2.0);
                scene.regions.push(region("pebbles", layout.circle(s, 0.0, rng.random_range(0.8..1.6))));
            }
            for _ in 0..4 {
                let (s, lateral) = (rng.random_range(0.0..45.0), rng.random_range(2.5..7.0));
                scene.regions.push(region("pebbles", layout.circle(s, lateral, rng.random_range(0.6..1.2))));
            }
            for _ in 0..rng.random_range(4..=7) {
                let s = rng.random_range(0.0..45.0);
                let lateral = rng.random_range(1.8..4.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                scene.regions.push(region("stones", layout.circle(s, lateral, rng.random_range(0.3..0.7))));
            }
            let (s, lateral) = (rng.random_range(10.0..35.0), rng.random_range(7.0..9.0));
            scene.regions.push(region("bank", layout.circle(s, lateral, 3.6)));
            scene.regions.push(region("pond", layout.circle(s, lateral, 3.0)));
            for _ in 0..rng.random_range(3..=6) {
                let (s, lateral) = (rng.random_range(0.0..45.0), rng.random_range(-4.0..4.0));
                scene.shadows.push(shadow(0.4, layout.circle(s, lateral, rng.random_range(1.5..3.0))));
            }
        }
        // A road with a grass verge the robot steps onto, hedges of the verge's texture on
        // the far side, a paved sidewalk it crosses, and buildings whose shadows fall
        // across all of them.
        "road_verge" => {
            scene.waypoints = waypoints(rng, 48.0, 2.0);
            let layout = Layout::new(&scene.waypoints, rng);
            scene.ground = "lawn".into();
            let width_m = rng.random_range(3.0..4.0);
            let length = layout.length();
            let (gap_from, gap_to) = (rng.random_range(0.3..0.45) * length, rng.random_range(0.55..0.65) * length);
            scene.regions.push(region("road", Shape::Path { width_m, along_m: Some([0.0, gap_from]) }));
            scene.regions.push(region("road", Shape::Path { width_m, along_m: Some([gap_to, length]) }));
            scene.regions.push(region("sidewalk", Shape::Side { side: Side::Left, beyond_m: 0.5 * width_m + 1.0 }));
            let crossing = rng.random_range(0.75..0.85) * length;
            scene.regions.push(region("sidewalk", Shape::Path { width_m, along_m: Some([crossing, crossing + 3.0]) }));
            for k in 0..5 {
                stand(
                    &mut scene,
                    layout.aligned_box(
                        "wall",
                        4.0 + k as f64 * 10.0,
                        0.5 * width_m + rng.random_range(5.0..7.0),
                        [8.0, 4.0, rng.random_range(5.0..10.0)],
                    ),
                );
            }
            for k in 0..rng.random_range(2..=4) {
                let s = 5.0 + k as f64 * 11.0 + rng.random_range(0.0..4.0);
                let lateral = -(0.5 * width_m + rng.random_range(1.2..3.0));
                stand(&mut scene, layout.aligned_box("hedge", s, lateral, [rng.random_range(3.0..6.0), 0.8, 1.2]));
            }
        }
        // A trail through undergrowth, leaf litter on it, mud puddles of the trail's
        // texture beside it, trunks, bushes and dappled shade.
        "forest_trail" => {
            scene.waypoints = waypoints(rng, 40.0, 3.0);
            let layout = Layout::new(&scene.waypoints, rng);
            scene.ground = "undergrowth".into();
            scene.sky = [0.55, 0.65, 0.60].map(|c: f32| c * rng.random_range(0.9..1.1));
            scene.regions.push(region("trail", Shape::Path { width_m: rng.random_range(1.4..2.0), along_m: None }));
            for k in 0..rng.random_range(3..=5) {
                let s = 3.0 + k as f64 * 8.0 + rng.random_range(0.0..3.0);
                scene.regions.push(region("leaf_litter", layout.circle(s, 0.0, rng.random_range(0.7..1.3))));
            }
            for _ in 0..rng.random_range(3..=5) {
                let s = rng.random_range(0.0..40.0);
                let lateral = rng.random_range(1.8..3.5) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                scene.regions.push(region("mud", layout.circle(s, lateral, rng.random_range(0.4..0.9))));
            }
            for _ in 0..rng.random_range(6..=10) {
                let s = rng.random_range(0.0..40.0);
                let lateral = rng.random_range(2.0..7.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let (trunk, cast) = layout.aligned_box("wood", s, lateral, [0.4, 0.4, 5.0]);
                scene.boxes.push(trunk);
                scene.shadows.push(ShadowSpec { darkness: 0.35, ..cast });
            }
            for _ in 0..rng.random_range(6..=10) {
                let (s, lateral) = (rng.random_range(0.0..40.0), rng.random_range(-3.0..3.0));
                scene.shadows.push(shadow(0.35, layout.circle(s, lateral, rng.random_range(0.6..1.5))));
            }
            scene.bushes.push(BushSpec {
                material: "foliage".into(),
                count: 35,
                lateral_m: [2.0, 9.0],
                radius_m: [0.35, 0.9],
                seed: seed % 1000,
            });
        }
        _ => unreachable!("SCENE_KINDS lists every generator"),
    }
    scene
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::library::Library;
    use crate::world::World;

    const SEEDS: std::ops::Range<u32> = 0..6;

    fn worlds(plan: &WalkPlan) -> Vec<World> {
        let library = Library::builtin().unwrap().with_materials(&plan.materials, &plan.name).unwrap();
        plan.scenes.iter().map(|(spec, _, _)| World::build(spec, &library).unwrap()).collect()
    }

    /// The traversable materials under the walked line, in order of first contact.
    fn walked_traversable(world: &World) -> Vec<String> {
        let mut walked: Vec<String> = Vec::new();
        let steps = (world.path.length() / 0.1) as usize;
        for k in 0..=steps {
            let (p, _) = world.path.at(k as f64 * 0.1);
            let m = world.material_at(p[0], p[1]);
            if m.traversable && !walked.contains(&m.name) {
                walked.push(m.name.clone());
            }
        }
        walked
    }

    #[test]
    fn every_walk_builds_and_holds_the_hard_cases() {
        for family in FAMILIES {
            let mut returning = 0;
            for seed in SEEDS {
                let plan = family_walk(family, seed).unwrap();
                let worlds = worlds(&plan);
                let firsts: Vec<&str> = plan.scenes.iter().map(|(s, _, _)| s.name.as_str()).collect();
                let distinct = firsts.iter().collect::<std::collections::BTreeSet<_>>().len();
                assert!((4..=6).contains(&distinct), "{}: {firsts:?}", plan.name);
                if firsts.len() > distinct {
                    returning += 1;
                    assert_eq!(firsts[0], firsts[firsts.len() - 1], "{}: only the first scene returns", plan.name);
                    assert_eq!(plan.scenes.last().unwrap().2, 0, "the return has no test frames of its own");
                }
                let mut far_traversable = false;
                for world in &worlds {
                    let name = &world.spec.name;
                    // Two traversable materials interleaved on the walked line.
                    let walked = walked_traversable(world);
                    assert!(walked.len() >= 2, "{}/{name}: walks only {walked:?}", plan.name);
                    // A non-traversable look-alike: the same texture as a traversable material.
                    let used: Vec<&str> = std::iter::once(world.spec.ground.as_str())
                        .chain(world.spec.regions.iter().map(|r| r.material.as_str()))
                        .chain(world.spec.boxes.iter().map(|b| b.material.as_str()))
                        .collect();
                    let texture = |m: &str| plan.materials.get(m).map(|s| (s.texture.clone(), s.traversable));
                    let look_alike = used.iter().filter_map(|m| texture(m)).any(|(t, trav)| {
                        !trav && used.iter().filter_map(|m| texture(m)).any(|(u, other)| other && u == t)
                    });
                    assert!(look_alike, "{}/{name}: no non-traversable look-alike in {used:?}", plan.name);
                    assert!(!world.shadows.is_empty(), "{}/{name}: no shadows", plan.name);
                    // Traversable ground 15 m to the side, far past a 3 m look-ahead.
                    let (p, yaw) = world.path.at(0.5 * world.path.length());
                    far_traversable |= [15.0, -15.0]
                        .iter()
                        .any(|l| world.material_at(p[0] - yaw.sin() * l, p[1] + yaw.cos() * l).traversable);
                }
                assert!(far_traversable, "{}: no traversable ground far from the path", plan.name);
            }
            assert!(returning >= 1, "{family}: no walk returns to its first scene");
            assert!(family_walk(family, 0).unwrap().scenes.len() > 4, "seed 0 returns");
        }
    }

    #[test]
    fn the_families_share_no_texture_for_any_material_and_no_walk() {
        for textures in [TextureSet::Builtin, TextureSet::Fetched] {
            for role in ROLES.iter().chain(&NOVEL_ROLES) {
                let (v, t) = (texture_of("validation", role.name, textures), texture_of("test", role.name, textures));
                assert_ne!(v, t, "{}", role.name);
            }
            for seed in SEEDS {
                let v = family_walk_with("validation", seed, textures).unwrap();
                let t = family_walk_with("test", seed, textures).unwrap();
                // Every role, novel ones included; each look-alike keeps its twin's texture.
                for (name, spec) in &v.materials {
                    if let Some(other) = t.materials.get(name) {
                        assert_ne!(spec.texture, other.texture, "{name}");
                    }
                }
                for walk in [&v, &t] {
                    for (name, spec) in walk.materials.iter().filter(|(n, _)| n.ends_with("_look_alike")) {
                        let twin = walk.materials.values().any(|m| m.traversable && m.texture == spec.texture);
                        assert!(!spec.traversable && twin, "{}: {name}", walk.name);
                    }
                }
                assert_ne!(v.scenes, t.scenes, "seed {seed}");
            }
        }
        // A walk is a function of its family and seed.
        let (a, b) = (family_walk("test", 4).unwrap(), family_walk("test", 4).unwrap());
        assert_eq!((a.scenes, a.materials, a.camera), (b.scenes, b.materials, b.camera));
    }

    #[test]
    fn the_fetched_set_changes_the_textures_of_its_roles_and_nothing_else() {
        for family in FAMILIES {
            let builtin = family_walk_with(family, 3, TextureSet::Builtin).unwrap();
            let fetched = family_walk_with(family, 3, TextureSet::Fetched).unwrap();
            assert_eq!(
                (&builtin.scenes, &builtin.probes, &builtin.camera),
                (&fetched.scenes, &fetched.probes, &fetched.camera)
            );
            let mut changed = 0;
            for (name, b) in &builtin.materials {
                let f = &fetched.materials[name];
                assert_eq!(
                    (b.dark, b.light, b.scale_m, b.traversable),
                    (f.dark, f.light, f.scale_m, f.traversable),
                    "{name}"
                );
                let role = name.strip_suffix("_look_alike").map_or(name.as_str(), |_| "");
                if FETCHED.iter().any(|(r, _, _)| *r == role) {
                    assert_ne!(b.texture, f.texture, "{family}: {name}");
                    changed += 1;
                } else if role.is_empty() {
                    // A look-alike follows its twin, whichever set that is from.
                } else {
                    assert_eq!(b.texture, f.texture, "{family}: {name}");
                }
            }
            assert_eq!(changed, FETCHED.len(), "{family}");
        }
    }

    #[test]
    fn a_folder_without_the_fetched_set_is_refused_naming_a_missing_file_and_the_fetch() {
        let dir = tempfile::tempdir().unwrap();
        let error = check_fetched_textures(dir.path()).unwrap_err().to_string();
        assert!(error.contains("grass01.png") && error.contains("cargo xtask fetch-textures"), "{error}");
    }

    #[test]
    fn walks_are_found_by_name_and_bad_names_are_refused() {
        assert_eq!(family_walk_by_name("validation-2").unwrap().unwrap().name, "validation-2");
        assert!(family_walk_by_name("five-scenes").is_none());
        let error = family_walk_by_name("test-x").unwrap().unwrap_err().to_string();
        assert!(error.contains("whole number"), "{error}");
        assert!(family_walk("train", 0).unwrap_err().to_string().contains("families: validation, test"));
    }

    #[test]
    fn the_convex_hull_of_a_box_and_its_shifted_copy_is_a_hexagon() {
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let points: Vec<[f64; 2]> = square.iter().flat_map(|p| [*p, [p[0] + 2.0, p[1] + 1.0]]).collect();
        let hull = convex_hull(points);
        assert_eq!(hull.len(), 6, "{hull:?}");
        assert!(hull.contains(&[0.0, 0.0]) && hull.contains(&[3.0, 2.0]));
    }
}

//! Renders a frame by ray casting: the ground plane first (material under each pixel's
//! ray), then boxes and bushes into a depth buffer over it, then light and sensor.
//! Ground truth is 255 exactly where the nearest surface a pixel sees is ground of a
//! traversable material; every pixel also keeps the material it sees, for the probe
//! frames' masks of what no train frame showed.

use imost_core::geometry::{MIN_DEPTH_M, PinholeCamera};
use imost_core::image::Rgb;
use imost_core::{Label, Mask, Pose, RgbImage};
use nalgebra::{Point2, Point3, Vector3};

use crate::library::Material;
use crate::noise::{hash2, value_noise};
use crate::world::{Bush, Obstacle, Person, World};

struct Buffers<'w> {
    width: usize,
    colour: Vec<[f32; 3]>,
    depth: Vec<f64>,
    label: Vec<Label>,
    source: Vec<Option<&'w Material>>,
}

/// A rendered frame: the image, its ground truth and the material each pixel sees
/// (`None`: the sky).
#[derive(Debug)]
pub struct Rendered<'w> {
    pub image: RgbImage,
    pub mask: Mask,
    pub sources: Vec<Option<&'w Material>>,
}

/// Renders `world` from `world_from_camera` (scene coordinates); `frame_seed` varies
/// the sensor noise.
pub fn render_frame<'w>(
    world: &'w World,
    camera: &PinholeCamera,
    world_from_camera: &Pose,
    frame_seed: u32,
) -> Rendered<'w> {
    let (width, height) = (camera.width as usize, camera.height as usize);
    let mut buffers = Buffers {
        width,
        colour: vec![[0.0; 3]; width * height],
        depth: vec![f64::INFINITY; width * height],
        label: vec![Label::NotTraversable; width * height],
        source: vec![None; width * height],
    };
    let origin: Point3<f64> = world_from_camera * Point3::origin();
    let rays: Vec<Vector3<f64>> = (0..width * height)
        .map(|i| {
            let pixel = Point2::new((i % width) as f64 + 0.5, (i / width) as f64 + 0.5);
            world_from_camera.rotation * camera.ray(&pixel)
        })
        .collect();
    ground_pass(world, camera, &origin, &rays, &mut buffers);
    for obstacle in &world.obstacles {
        box_pass(obstacle, camera, world_from_camera, &origin, &rays, &mut buffers);
    }
    for bush in &world.bushes {
        bush_pass(bush, camera, world_from_camera, &origin, &rays, &mut buffers);
    }
    for person in &world.people {
        person_pass(person, camera, world_from_camera, &origin, &rays, &mut buffers);
    }
    let (image, mask) = finish(world, &rays, &buffers, camera, frame_seed);
    Rendered { image, mask, sources: buffers.source }
}

fn ground_pass<'w>(
    world: &'w World,
    camera: &PinholeCamera,
    origin: &Point3<f64>,
    rays: &[Vector3<f64>],
    b: &mut Buffers<'w>,
) {
    let shading = world.spec.lighting.shading;
    for (i, dir) in rays.iter().enumerate() {
        if dir.z >= -1e-9 || origin.z <= 0.0 {
            continue;
        }
        let t = -origin.z / dir.z;
        let hit = origin + dir * t;
        let material = world.material_at(hit.x, hit.y);
        let distance = t * dir.norm();
        let obliquity = (-dir.z / dir.norm()).max(0.02);
        let footprint_m = distance / camera.fx / obliquity.sqrt();
        let light = (1.0 + shading * (2.0 * value_noise(hit.x / 7.0, hit.y / 7.0, world.spec.seed ^ 0xabcd) - 1.0))
            * world.light_at(hit.x, hit.y);
        b.colour[i] = material.colour(hit.x, hit.y, footprint_m).map(|c| c * light);
        b.depth[i] = distance;
        b.label[i] = if material.traversable { Label::Traversable } else { Label::NotTraversable };
        b.source[i] = Some(material);
    }
}

/// The pixel rectangle (x0, y0, x1, y1) that the convex hull of `corners` may cover,
/// clamped to the image; the whole image when part of it is behind the camera.
fn screen_rows(
    camera: &PinholeCamera,
    world_from_camera: &Pose,
    corners: &[Point3<f64>],
) -> Option<(usize, usize, usize, usize)> {
    let camera_from_world = world_from_camera.inverse();
    let (w, h) = (camera.width as f64, camera.height as f64);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut any_in_front = false;
    for corner in corners {
        let p = camera_from_world * corner;
        if p.z < MIN_DEPTH_M {
            // Part of it is behind the camera: its projection is unbounded.
            (x0, y0, x1, y1) = (0.0, 0.0, w, h);
            continue;
        }
        any_in_front = true;
        if let Some(q) = camera.project(&p) {
            (x0, y0, x1, y1) = (x0.min(q.x), y0.min(q.y), x1.max(q.x), y1.max(q.y));
        }
    }
    if !any_in_front || x1 < 0.0 || y1 < 0.0 || x0 >= w || y0 >= h {
        return None;
    }
    Some((x0.max(0.0) as usize, y0.max(0.0) as usize, (x1.ceil().min(w)) as usize, (y1.ceil().min(h)) as usize))
}

fn box_pass<'w>(
    o: &'w Obstacle,
    camera: &PinholeCamera,
    world_from_camera: &Pose,
    origin: &Point3<f64>,
    rays: &[Vector3<f64>],
    b: &mut Buffers<'w>,
) {
    let (c, s) = (o.yaw.cos(), o.yaw.sin());
    let centre = Vector3::new(o.centre[0], o.centre[1], o.half[2]);
    let to_world = |l: Vector3<f64>| Vector3::new(c * l.x - s * l.y, s * l.x + c * l.y, l.z);
    let to_local = |v: Vector3<f64>| Vector3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z);
    let corners: Vec<Point3<f64>> = (0..8)
        .map(|k| {
            let sign = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            Point3::from(centre + to_world(Vector3::new(sign(1) * o.half[0], sign(2) * o.half[1], sign(4) * o.half[2])))
        })
        .collect();
    let Some((x0, y0, x1, y1)) = screen_rows(camera, world_from_camera, &corners) else {
        return;
    };
    let local_origin = to_local(origin.coords - centre);
    let sun = Vector3::new(0.4, 0.3, 0.87).normalize();
    for y in y0..y1 {
        for x in x0..x1 {
            let i = y * b.width + x;
            let d = to_local(rays[i]);
            let (mut t_near, mut t_far, mut axis, mut sign) = (f64::NEG_INFINITY, f64::INFINITY, 0, 1.0);
            let mut miss = false;
            for k in 0..3 {
                if d[k].abs() < 1e-12 {
                    if local_origin[k].abs() > o.half[k] {
                        miss = true;
                        break;
                    }
                    continue;
                }
                let (ta, tb) = ((-o.half[k] - local_origin[k]) / d[k], (o.half[k] - local_origin[k]) / d[k]);
                let (lo, hi) = if ta < tb { (ta, tb) } else { (tb, ta) };
                if lo > t_near {
                    t_near = lo;
                    axis = k;
                    sign = if ta < tb { -1.0 } else { 1.0 };
                }
                t_far = t_far.min(hi);
            }
            if miss || t_near > t_far || t_near <= 0.0 {
                continue;
            }
            let distance = t_near * rays[i].norm();
            if distance >= b.depth[i] {
                continue;
            }
            let hit = local_origin + d * t_near;
            let (u, v) = match axis {
                0 => (hit.y, hit.z),
                1 => (hit.x, hit.z),
                _ => (hit.x, hit.y),
            };
            let mut normal = Vector3::zeros();
            normal[axis] = sign;
            let lambert = 0.65 + 0.35 * to_world(normal).dot(&sun).max(0.0) as f32;
            let footprint_m = distance / camera.fx;
            b.colour[i] = o.material.colour(u + 100.0, v + 100.0, footprint_m).map(|c| c * lambert);
            b.depth[i] = distance;
            b.label[i] = Label::NotTraversable;
            b.source[i] = Some(&o.material);
        }
    }
}

fn bush_pass<'w>(
    bush: &'w Bush,
    camera: &PinholeCamera,
    world_from_camera: &Pose,
    origin: &Point3<f64>,
    rays: &[Vector3<f64>],
    b: &mut Buffers<'w>,
) {
    let r = bush.radius_m;
    let centre = Point3::new(bush.centre[0], bush.centre[1], 0.85 * r);
    let Some(sprite) = Sprite::facing(centre, origin) else {
        return;
    };
    let extent = [(-1.2 * r, -r), (1.2 * r, 1.2 * r)];
    sprite.trace(extent, camera, world_from_camera, origin, rays, b, |b, i, hit, distance| {
        let (a, c) = ((hit - centre).dot(&sprite.right) / r, (hit.z - centre.z) / r);
        if hit.z < 0.0 {
            return;
        }
        // A lumpy silhouette with gaps between the leaves: alpha-tested.
        let angle = c.atan2(a);
        let rim = 0.8 + 0.35 * value_noise(angle * 2.5 + 10.0, 0.0, bush.seed);
        let leaves = value_noise(a * 5.0 + 50.0, c * 5.0, bush.seed ^ 0x77);
        if a * a + c * c > f64::from(rim * rim) || leaves < 0.22 {
            return;
        }
        let occlusion = 0.55 + 0.45 * ((c + 1.0) / 2.0).clamp(0.0, 1.0) as f32;
        b.colour[i] = bush.material.colour(hit.x + a * r, hit.z + c * r, distance / camera.fx).map(|v| v * occlusion);
        b.depth[i] = distance;
        b.label[i] = Label::NotTraversable;
        b.source[i] = Some(&bush.material);
    });
}

/// A camera-facing plane through `anchor`, upright: bushes and people.
struct Sprite {
    anchor: Point3<f64>,
    facing: Vector3<f64>,
    right: Vector3<f64>,
}

impl Sprite {
    /// The sprite at `anchor` turned towards `origin`; `None` when the camera stands on it.
    fn facing(anchor: Point3<f64>, origin: &Point3<f64>) -> Option<Self> {
        let mut facing = Vector3::new(anchor.x - origin.x, anchor.y - origin.y, 0.0);
        if facing.norm() < 1e-6 {
            return None;
        }
        facing.normalize_mut();
        Some(Self { anchor, facing, right: Vector3::new(-facing.y, facing.x, 0.0) })
    }

    /// Calls `visit(buffers, pixel, hit, distance)` for every pixel whose ray meets the
    /// plane in front of the camera and nearer than what the pixel already shows, within
    /// the screen box of `extent` ([(right, up) of one corner, of the other], metres from
    /// the anchor).
    #[allow(clippy::too_many_arguments)]
    fn trace<'w>(
        &self,
        extent: [(f64, f64); 2],
        camera: &PinholeCamera,
        world_from_camera: &Pose,
        origin: &Point3<f64>,
        rays: &[Vector3<f64>],
        b: &mut Buffers<'w>,
        mut visit: impl FnMut(&mut Buffers<'w>, usize, Point3<f64>, f64),
    ) {
        let [(a0, c0), (a1, c1)] = extent;
        let corners: Vec<Point3<f64>> = [(a0, c0), (a1, c0), (a0, c1), (a1, c1)]
            .iter()
            .map(|&(a, c)| self.anchor + self.right * a + Vector3::z() * c)
            .collect();
        let Some((x0, y0, x1, y1)) = screen_rows(camera, world_from_camera, &corners) else {
            return;
        };
        for y in y0..y1 {
            for x in x0..x1 {
                let i = y * b.width + x;
                let d = rays[i];
                let denom = d.dot(&self.facing);
                if denom <= 1e-9 {
                    continue;
                }
                let t = (self.anchor - origin).dot(&self.facing) / denom;
                let distance = t * d.norm();
                if t <= 0.0 || distance >= b.depth[i] {
                    continue;
                }
                visit(b, i, origin + d * t, distance);
            }
        }
    }
}

/// A person as a camera-facing sprite: in its plane, `a` metres right of the feet and
/// `c` metres up, a head of skin, a torso and arms of the shirt, two legs of the
/// trousers.
fn person_pass<'w>(
    person: &'w Person,
    camera: &PinholeCamera,
    world_from_camera: &Pose,
    origin: &Point3<f64>,
    rays: &[Vector3<f64>],
    b: &mut Buffers<'w>,
) {
    let h = person.height_m;
    let feet = Point3::new(person.centre[0], person.centre[1], 0.0);
    let Some(sprite) = Sprite::facing(feet, origin) else {
        return;
    };
    sprite.trace([(-0.2 * h, 0.0), (0.2 * h, h)], camera, world_from_camera, origin, rays, b, |b, i, hit, distance| {
        let (a, c) = ((hit - feet).dot(&sprite.right) / h, hit.z / h);
        let head = a * a + (c - 0.9) * (c - 0.9) <= 0.075 * 0.075;
        let neck = a.abs() <= 0.04 && (0.8..0.86).contains(&c);
        let torso = a.abs() <= 0.13 && (0.5..0.82).contains(&c);
        let arms = a.abs() <= 0.18 && (0.52..0.8).contains(&c);
        let legs = (0.02..=0.12).contains(&a.abs()) && (0.0..0.5).contains(&c);
        let material = if head || neck {
            &person.skin
        } else if torso || arms {
            &person.shirt
        } else if legs {
            &person.trousers
        } else {
            return;
        };
        let shade = 0.7 + 0.3 * c.clamp(0.0, 1.0) as f32;
        b.colour[i] = material.colour(a * h + 50.0, c * h, distance / camera.fx).map(|v| v * shade);
        b.depth[i] = distance;
        b.label[i] = Label::NotTraversable;
        b.source[i] = Some(material);
    });
}

fn finish(
    world: &World,
    rays: &[Vector3<f64>],
    b: &Buffers,
    camera: &PinholeCamera,
    frame_seed: u32,
) -> (RgbImage, Mask) {
    let (width, height) = (camera.width, camera.height);
    let lighting = &world.spec.lighting;
    let sky = world.spec.sky;
    let mut image = RgbImage::new(width, height);
    for (i, dir) in rays.iter().enumerate() {
        let colour: [f32; 3] = if b.depth[i].is_finite() {
            let haze = (-b.depth[i] / lighting.haze_m.max(1e-3)).exp() as f32;
            std::array::from_fn(|c| b.colour[i][c] * haze + sky[c] * (1.0 - haze))
        } else {
            let elevation = (dir.z / dir.norm()).clamp(0.0, 1.0) as f32;
            std::array::from_fn(|c| sky[c] * (1.0 - 0.3 * elevation) + 0.3 * elevation * [0.55, 0.68, 0.95][c])
        };
        let (x, y) = ((i % width as usize) as u32, (i / width as usize) as u32);
        let noise = (hash2(i64::from(x) + i64::from(frame_seed) * 7717, i64::from(y), world.spec.seed) - 0.5)
            * 2.0
            * lighting.noise;
        let pixel: [u8; 3] = std::array::from_fn(|c| {
            let v = colour[c] * lighting.exposure * lighting.white_balance[c] + noise;
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        });
        image.put_pixel(x, y, Rgb(pixel));
    }
    let mask = Mask::new(width as usize, height as usize, b.label.clone())
        .unwrap_or_else(|_| Mask::filled(width as usize, height as usize, Label::NotTraversable));
    (image, mask)
}

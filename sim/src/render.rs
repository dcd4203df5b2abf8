//! Ray-casts the ground plane (z = 0) for every pixel: colour from the material under
//! the ray, ground truth from its traversable flag, sky above the horizon.

use imost_core::geometry::PinholeCamera;
use imost_core::image::Rgb;
use imost_core::{Label, Mask, Pose, RgbImage};
use nalgebra::{Point2, Point3};

use crate::material::hash2;
use crate::scene::SceneSpec;

/// Renders one frame seen from `world_from_camera`; `frame_seed` varies sensor noise.
pub fn render_frame(
    scene: &SceneSpec,
    camera: &PinholeCamera,
    world_from_camera: &Pose,
    frame_seed: u32,
) -> (RgbImage, Mask) {
    let (width, height) = (camera.width, camera.height);
    let mut image = RgbImage::new(width, height);
    let mut mask = Mask::filled(width as usize, height as usize, Label::NotTraversable);
    let origin: Point3<f64> = world_from_camera * Point3::origin();
    for v in 0..height {
        for u in 0..width {
            let ray_in_camera = camera.ray(&Point2::new(f64::from(u) + 0.5, f64::from(v) + 0.5));
            let dir = world_from_camera.rotation * ray_in_camera;
            let colour = if dir.z < -1e-9 && origin.z > 0.0 {
                let t = -origin.z / dir.z;
                let hit = origin + dir * t;
                let (material, _) = scene.material_at(hit.x, hit.y);
                // Pixel size on the ground: distance × angular size / obliquity.
                let obliquity = (-dir.z / dir.norm()).max(0.05);
                let footprint_m = t * dir.norm() / camera.fx / obliquity;
                if material.traversable {
                    mask.set(u as usize, v as usize, Label::Traversable);
                }
                let lit = material.shade(hit.x, hit.y, footprint_m, scene.seed);
                // Low-frequency shading (clouds, terrain undulation).
                let shade = 0.85 + 0.3 * f64::from(hash_smooth(hit.x * 0.15, hit.y * 0.15, scene.seed ^ 0xabcd));
                lit.map(|c| c * shade as f32)
            } else {
                let elevation = (dir.z / dir.norm()).clamp(0.0, 1.0) as f32;
                std::array::from_fn(|c| {
                    scene.sky[c] * (1.0 - 0.35 * elevation) + 0.35 * elevation * [0.55, 0.7, 0.95][c]
                })
            };
            let noise = (hash2(i64::from(u) + i64::from(frame_seed) * 7717, i64::from(v), scene.seed) - 0.5)
                * 2.0
                * scene.noise;
            let pixel = colour.map(|c| ((c * scene.exposure + noise).clamp(0.0, 1.0) * 255.0).round() as u8);
            image.put_pixel(u, v, Rgb(pixel));
        }
    }
    (image, mask)
}

/// Smooth value noise in [0, 1] for shading.
fn hash_smooth(x: f64, y: f64, seed: u32) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let (ix, iy) = (x0 as i64, y0 as i64);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t * t * (3.0 - 2.0 * t);
    let top = lerp(hash2(ix, iy, seed), hash2(ix + 1, iy, seed), fx);
    let bottom = lerp(hash2(ix, iy + 1, seed), hash2(ix + 1, iy + 1, seed), fx);
    lerp(top, bottom, fy)
}

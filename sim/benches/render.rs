//! Render speed of the built-in five-scene walk at 320×240 on one thread.
//!
//! `cargo bench -p imost-sim --bench render` (or `cargo xtask bench sim`). Per scene: ms
//! per frame, frames per second, and the ratio to PNG-encoding the same frame,
//! measured in the same run.

use std::hint::black_box;
use std::time::Instant;

use imost_sim::library::Library;
use imost_sim::render::render_frame;
use imost_sim::world::World;

fn main() {
    let plan = imost_sim::builtin_walk("five-scenes").expect("built-in walk");
    let meta = plan.meta();
    let library = Library::builtin().expect("built-in materials");
    println!("{:<12} {:>10} {:>10} {:>16}", "scene", "ms/frame", "frames/s", "render / PNG");
    let (mut total_frames, mut total_s) = (0usize, 0.0f64);
    for (spec, _, _) in &plan.scenes {
        let world = World::build(spec, &library).expect("preset builds");
        let frames = 40;
        let poses: Vec<_> = (0..frames)
            .map(|k| {
                let (p, yaw) = world.path.at(k as f64 / frames as f64 * world.path.length());
                imost_core::Pose::from_parts(
                    nalgebra::Translation3::new(p[0], p[1], 0.45),
                    nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                ) * meta.base_from_camera
            })
            .collect();
        let start = Instant::now();
        let mut last = None;
        for (k, pose) in poses.iter().enumerate() {
            last = Some(black_box(render_frame(&world, &meta.camera, pose, k as u32)));
        }
        let render_s = start.elapsed().as_secs_f64() / frames as f64;
        let image = last.expect("frames rendered").image;
        let start = Instant::now();
        for _ in 0..10 {
            let mut png = Vec::new();
            image.write_to(&mut std::io::Cursor::new(&mut png), imost_core::image::ImageFormat::Png).expect("encode");
            black_box(png);
        }
        let png_s = start.elapsed().as_secs_f64() / 10.0;
        println!("{:<12} {:>10.2} {:>10.1} {:>16.2}", spec.name, render_s * 1e3, 1.0 / render_s, render_s / png_s);
        total_frames += frames;
        total_s += render_s * frames as f64;
    }
    println!("all five scenes: {:.1} frames/s on one thread", total_frames as f64 / total_s);
}

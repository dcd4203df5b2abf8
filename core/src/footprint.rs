//! Footprint supervision: the robot's future foot centres projected into a past image
//! (paper Sec. III-B, equation (1)) and WVN's footprint swath, rasterised.

use std::ops::Range;

use nalgebra::{Point2, Point3, Vector3};

use crate::geometry::{MIN_DEPTH_M, PinholeCamera, Pose};
use crate::mask::{Label, Mask};

/// How far ahead footprints supervise an image, and how wide the robot is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootprintParams {
    /// Path length ahead of the image whose footprints are used, metres (paper's d_max).
    pub d_max_m: f64,
    /// Width of the swath the feet sweep, metres (WVN: 0.3).
    pub footprint_width_m: f64,
}

/// A prompt point in continuous pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PromptPoint {
    pub x: f64,
    pub y: f64,
    /// Positive prompts mark traversable ground, negative ones non-traversable.
    pub positive: bool,
}

/// What the footprints say about one image: sparse points and the dense swath.
#[derive(Debug, Clone, PartialEq)]
pub struct FootprintPrompts {
    /// Projected foot centres that land on the image, nearest first.
    pub points: Vec<PromptPoint>,
    /// The swath between consecutive footprints: `Traversable` inside, `Unknown` elsewhere.
    pub swath: Mask,
}

impl FootprintPrompts {
    /// No supervision for an image of this size.
    pub fn empty(width: usize, height: usize) -> Self {
        Self { points: Vec::new(), swath: Mask::filled(width, height, Label::Unknown) }
    }
}

/// The foot centre of a pose, in the world frame: world_from_base · base_from_footprint.
pub fn foot_centre_in_world(world_from_base: &Pose, base_from_footprint: &Pose) -> Point3<f64> {
    (world_from_base * base_from_footprint) * Point3::origin()
}

/// Indices of the trajectory poses whose foot centres supervise frame `frame`: the frame
/// itself and those after it while the path length stays within `d_max_m`. A step
/// longer than `d_max_m` between consecutive poses (a new recording or scene) ends it.
pub fn look_ahead(world_from_base: &[Pose], base_from_footprint: &Pose, frame: usize, d_max_m: f64) -> Range<usize> {
    if frame >= world_from_base.len() {
        return frame..frame;
    }
    let mut travelled = 0.0;
    let mut previous = foot_centre_in_world(&world_from_base[frame], base_from_footprint);
    let mut end = frame + 1;
    for pose in &world_from_base[frame + 1..] {
        let centre = foot_centre_in_world(pose, base_from_footprint);
        let step = (centre - previous).norm();
        if step > d_max_m {
            break;
        }
        travelled += step;
        if travelled > d_max_m {
            break;
        }
        previous = centre;
        end += 1;
    }
    frame..end
}

/// Projects the footprints ahead of `frame` into its image: equation (1),
/// p_in_camera = camera_from_world · world_from_base_k · base_from_footprint · 0, for each
/// pose k of the look-ahead. Points behind the camera or off the image are dropped.
/// `world_from_base` holds the train poses only, in time order.
pub fn project_footprints(
    camera: &PinholeCamera,
    base_from_camera: &Pose,
    base_from_footprint: &Pose,
    world_from_base: &[Pose],
    frame: usize,
    params: &FootprintParams,
) -> FootprintPrompts {
    let (width, height) = (camera.width as usize, camera.height as usize);
    let mut prompts = FootprintPrompts::empty(width, height);
    let Some(world_from_base_i) = world_from_base.get(frame) else {
        return prompts;
    };
    let camera_from_world = (world_from_base_i * base_from_camera).inverse();
    let range = look_ahead(world_from_base, base_from_footprint, frame, params.d_max_m);
    for k in range.clone() {
        let p_in_camera = camera_from_world * foot_centre_in_world(&world_from_base[k], base_from_footprint);
        if let Some(pixel) = camera.project(&p_in_camera).filter(|p| camera.contains(p)) {
            prompts.points.push(PromptPoint { x: pixel.x, y: pixel.y, positive: true });
        }
    }
    let half_width = 0.5 * params.footprint_width_m;
    let corners = |k: usize| {
        let world_from_footprint = world_from_base[k] * base_from_footprint;
        let centre = world_from_footprint * Point3::origin();
        let lateral: Vector3<f64> = world_from_footprint.rotation * Vector3::y() * half_width;
        (centre + lateral, centre - lateral)
    };
    for k in range.start..range.end.saturating_sub(1) {
        let (left_a, right_a) = corners(k);
        let (left_b, right_b) = corners(k + 1);
        let quad: Vec<Point3<f64>> = [left_a, left_b, right_b, right_a].iter().map(|p| camera_from_world * p).collect();
        let clipped = clip_to_front(&quad, MIN_DEPTH_M);
        let pixels: Vec<Point2<f64>> = clipped.iter().filter_map(|p| camera.project(p)).collect();
        fill_polygon(&mut prompts.swath, &pixels, Label::Traversable);
    }
    prompts
}

/// Sutherland–Hodgman clip of a polygon (camera frame) to the half-space z ≥ `near`,
/// so a quad reaching behind the camera still rasterises its visible part.
fn clip_to_front(polygon: &[Point3<f64>], near: f64) -> Vec<Point3<f64>> {
    let mut out = Vec::with_capacity(polygon.len() + 2);
    for (i, current) in polygon.iter().enumerate() {
        let next = &polygon[(i + 1) % polygon.len()];
        let (inside_current, inside_next) = (current.z >= near, next.z >= near);
        if inside_current {
            out.push(*current);
        }
        if inside_current != inside_next {
            let t = (near - current.z) / (next.z - current.z);
            let mut crossing = current + (next - current) * t;
            // Exactly on the plane, so rounding cannot put it behind the camera.
            crossing.z = near;
            out.push(crossing);
        }
    }
    out
}

/// Sets `label` on every pixel whose centre lies inside the polygon (even–odd rule).
pub fn fill_polygon(mask: &mut Mask, polygon: &[Point2<f64>], label: Label) {
    if polygon.len() < 3 {
        return;
    }
    let (width, height) = (mask.width(), mask.height());
    let min_y = polygon.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let max_y = polygon.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
    if !(min_y.is_finite() && max_y.is_finite()) {
        return;
    }
    let first_row = (min_y - 0.5).ceil().max(0.0) as usize;
    let last_row = ((max_y - 0.5).floor().min(height as f64 - 1.0)).max(-1.0);
    if last_row < 0.0 {
        return;
    }
    let mut crossings = Vec::with_capacity(polygon.len());
    for row in first_row..=last_row as usize {
        let yc = row as f64 + 0.5;
        crossings.clear();
        for (i, a) in polygon.iter().enumerate() {
            let b = &polygon[(i + 1) % polygon.len()];
            if (a.y <= yc && yc < b.y) || (b.y <= yc && yc < a.y) {
                crossings.push(a.x + (yc - a.y) / (b.y - a.y) * (b.x - a.x));
            }
        }
        crossings.sort_by(f64::total_cmp);
        for pair in crossings.chunks_exact(2) {
            // Pixel x is inside when its centre x + 0.5 lies in [pair[0], pair[1]).
            let start = (pair[0] - 0.5).ceil().max(0.0);
            let end = (pair[1] - 0.5).ceil().min(width as f64);
            if end > start {
                for x in start as usize..end as usize {
                    mask.set(x, row, label);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose_from_parts;
    use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

    const OPTICAL: [f64; 4] = [-0.5, 0.5, -0.5, 0.5];

    fn base_at(x: f64, y: f64) -> Pose {
        pose_from_parts([x, y, 0.45], [0.0, 0.0, 0.0, 1.0]).unwrap()
    }

    fn forward_camera() -> (PinholeCamera, Pose, Pose) {
        let camera = PinholeCamera { width: 320, height: 240, fx: 260.0, fy: 260.0, cx: 160.0, cy: 120.0 };
        // Camera 0.15 m above the base (0.6 m above ground), looking along base x.
        let base_from_camera = pose_from_parts([0.0, 0.0, 0.15], OPTICAL).unwrap();
        let base_from_footprint = pose_from_parts([0.0, 0.0, -0.45], [0.0, 0.0, 0.0, 1.0]).unwrap();
        (camera, base_from_camera, base_from_footprint)
    }

    #[test]
    fn points_ahead_project_to_rows_known_by_hand() {
        let (camera, base_from_camera, base_from_footprint) = forward_camera();
        let poses: Vec<Pose> = (0..10).map(|k| base_at(0.5 * k as f64, 0.0)).collect();
        let params = FootprintParams { d_max_m: 3.0, footprint_width_m: 0.3 };
        let prompts = project_footprints(&camera, &base_from_camera, &base_from_footprint, &poses, 0, &params);
        // Foot centres at d = 0, 0.5, …, 3.0 m ahead; row v = cy + fy·0.6/d. d = 0 is at the
        // camera (dropped), d = 0.5 and 1.0 fall below the image (v = 432, 276).
        let rows: Vec<f64> = prompts.points.iter().map(|p| p.y).collect();
        let expected = [1.5, 2.0, 2.5, 3.0].map(|d| 120.0 + 260.0 * 0.6 / d);
        assert_eq!(rows.len(), expected.len());
        for (row, want) in rows.iter().zip(expected) {
            assert!((row - want).abs() < 1e-9, "{row} vs {want}");
        }
        assert!(prompts.points.iter().all(|p| (p.x - 160.0).abs() < 1e-9 && p.positive));
    }

    #[test]
    fn look_ahead_stops_at_d_max_and_at_jumps() {
        let (_, _, base_from_footprint) = forward_camera();
        let straight: Vec<Pose> = (0..10).map(|k| base_at(0.5 * k as f64, 0.0)).collect();
        assert_eq!(look_ahead(&straight, &base_from_footprint, 0, 3.0), 0..7);
        assert_eq!(look_ahead(&straight, &base_from_footprint, 0, 2.9), 0..6);
        assert_eq!(look_ahead(&straight, &base_from_footprint, 8, 3.0), 8..10);
        let jump: Vec<Pose> = [0.0, 1.0, 2.0, 100.0, 101.0].iter().map(|&x| base_at(x, 0.0)).collect();
        assert_eq!(look_ahead(&jump, &base_from_footprint, 0, 3.0), 0..3);
        assert_eq!(look_ahead(&jump, &base_from_footprint, 3, 3.0), 3..5);
        assert_eq!(look_ahead(&jump, &base_from_footprint, 7, 3.0), 7..7);
    }

    #[test]
    fn path_length_not_straight_distance_bounds_the_look_ahead() {
        let (_, _, base_from_footprint) = forward_camera();
        // A zig-zag: each step is 1 m long but the walk returns towards the start.
        let zigzag: Vec<Pose> =
            [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)].iter().map(|&(x, y)| base_at(x, y)).collect();
        assert_eq!(look_ahead(&zigzag, &base_from_footprint, 0, 3.0), 0..4);
    }

    #[test]
    fn swath_seen_from_above_is_the_expected_rectangle() {
        // Camera 2 m above the ground looking straight down: camera x = −base y,
        // camera y = −base x, camera z = −base z.
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ]));
        let base_from_camera =
            Pose::from_parts(Translation3::new(0.5, 0.0, 1.55), UnitQuaternion::from_rotation_matrix(&rotation));
        let base_from_footprint = pose_from_parts([0.0, 0.0, -0.45], [0.0, 0.0, 0.0, 1.0]).unwrap();
        let camera = PinholeCamera { width: 100, height: 100, fx: 100.0, fy: 100.0, cx: 50.0, cy: 50.0 };
        let poses = vec![base_at(0.0, 0.0), base_at(1.0, 0.0)];
        let params = FootprintParams { d_max_m: 3.0, footprint_width_m: 0.4 };
        let prompts = project_footprints(&camera, &base_from_camera, &base_from_footprint, &poses, 0, &params);
        // Ground (x, y) maps to u = 50 − 50·y, v = 50 − 50·(x − 0.5): the 1 m × 0.4 m quad
        // covers u ∈ [40, 60), v ∈ [25, 75): 20 × 50 pixels.
        assert_eq!(prompts.swath.count(Label::Traversable), 1000);
        for y in 0..100 {
            for x in 0..100 {
                let inside = (40..60).contains(&x) && (25..75).contains(&y);
                assert_eq!(prompts.swath.get(x, y) == Label::Traversable, inside, "pixel ({x}, {y})");
            }
        }
        let points: Vec<(f64, f64)> = prompts.points.iter().map(|p| (p.x, p.y)).collect();
        assert_eq!(points.len(), 2);
        for ((x, y), (want_x, want_y)) in points.into_iter().zip([(50.0, 75.0), (50.0, 25.0)]) {
            assert!((x - want_x).abs() < 1e-9 && (y - want_y).abs() < 1e-9, "({x}, {y})");
        }
        // The last pose has no successor, so no swath.
        let last = project_footprints(&camera, &base_from_camera, &base_from_footprint, &poses, 1, &params);
        assert_eq!(last.swath.count(Label::Traversable), 0);
    }

    #[test]
    fn swath_reaching_behind_the_camera_is_clipped_not_dropped() {
        let (camera, base_from_camera, base_from_footprint) = forward_camera();
        // The quad from the robot's own feet (under the camera, depth 0) to 2 m ahead.
        let poses = vec![base_at(0.0, 0.0), base_at(2.0, 0.0)];
        let params = FootprintParams { d_max_m: 3.0, footprint_width_m: 0.3 };
        let prompts = project_footprints(&camera, &base_from_camera, &base_from_footprint, &poses, 0, &params);
        let swath = &prompts.swath;
        assert!(swath.count(Label::Traversable) > 0);
        // The far edge is at d = 2 m: row 120 + 260·0.6/2 = 198; nothing above it.
        for y in 0..198 {
            for x in 0..320 {
                assert_eq!(swath.get(x, y), Label::Unknown, "pixel ({x}, {y}) above the far edge");
            }
        }
        // At the bottom row (v = 239.5, d = 156/119.5 m) the swath is 0.3 m wide:
        // 260·0.3/d ≈ 59.75 pixels around cx.
        let bottom: usize = (0..320).filter(|&x| swath.get(x, 239) == Label::Traversable).count();
        assert!((bottom as f64 - 59.75).abs() <= 1.0, "bottom row width {bottom}");
    }

    #[test]
    fn fill_polygon_is_exact_on_pixel_boundaries() {
        let mut mask = Mask::filled(10, 10, Label::Unknown);
        let square = [Point2::new(2.0, 3.0), Point2::new(6.0, 3.0), Point2::new(6.0, 5.0), Point2::new(2.0, 5.0)];
        fill_polygon(&mut mask, &square, Label::Traversable);
        assert_eq!(mask.count(Label::Traversable), 8);
        assert_eq!(mask.get(2, 3), Label::Traversable);
        assert_eq!(mask.get(6, 3), Label::Unknown);
        // A triangle whose corners are off the image is clipped to it.
        let mut mask = Mask::filled(10, 10, Label::Unknown);
        fill_polygon(
            &mut mask,
            &[Point2::new(-50.0, -50.0), Point2::new(60.0, -50.0), Point2::new(5.0, 60.0)],
            Label::Traversable,
        );
        assert!(mask.count(Label::Traversable) > 50);
    }
}

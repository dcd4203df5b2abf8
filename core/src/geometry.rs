//! Poses (`a_from_b` isometries, metres) and the pinhole camera.

use nalgebra::{Isometry3, Point2, Point3, Quaternion, Translation3, UnitQuaternion};

/// A rigid transform. Name each value `a_from_b`: it maps points in frame `b` to frame `a`.
pub type Pose = Isometry3<f64>;

/// How far a quaternion's norm may stray from 1 before it is refused, not renormalised.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Builds a pose from a translation and an `[x, y, z, w]` quaternion, refusing
/// non-finite values and quaternions that are not unit (within
/// [`QUATERNION_NORM_TOLERANCE`]). The message says which part is wrong.
pub fn pose_from_parts(translation: [f64; 3], rotation_xyzw: [f64; 4]) -> Result<Pose, String> {
    if let Some(v) = translation.iter().find(|v| !v.is_finite()) {
        return Err(format!("translation must be finite, found {v}"));
    }
    if let Some(v) = rotation_xyzw.iter().find(|v| !v.is_finite()) {
        return Err(format!("quaternion must be finite, found {v}"));
    }
    let [x, y, z, w] = rotation_xyzw;
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(format!("quaternion must have unit norm, found norm {norm:.6}"));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// How far a 4×4 matrix's rotation block may stray from orthonormal (largest entry of
/// RᵀR − I) before it is refused.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Builds a pose from a 4×4 homogeneous matrix (rows), refusing non-finite values, a
/// last row other than (0, 0, 0, 1), and a rotation block that is not a proper rotation
/// (within [`ROTATION_TOLERANCE`]): scaling, shear and reflections are not poses.
pub fn pose_from_matrix(rows: &[[f64; 4]; 4]) -> Result<Pose, String> {
    if let Some(v) = rows.iter().flatten().find(|v| !v.is_finite()) {
        return Err(format!("the matrix must be finite, found {v}"));
    }
    if rows[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("the last row must be (0, 0, 0, 1), found {:?}", rows[3]));
    }
    let r = nalgebra::Matrix3::from_fn(|i, j| rows[i][j]);
    let off = (r.transpose() * r - nalgebra::Matrix3::identity()).abs().max();
    if off > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
        return Err(format!(
            "the upper-left 3×3 block must be a rotation (orthonormal, determinant +1); RᵀR differs from I by {off:.2e}, \
             determinant {:.6}",
            r.determinant()
        ));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::new(rows[0][3], rows[1][3], rows[2][3]), rotation))
}

/// The `[x, y, z, w]` quaternion of a pose.
pub fn rotation_xyzw(pose: &Pose) -> [f64; 4] {
    let q = pose.rotation.quaternion();
    [q.i, q.j, q.k, q.w]
}

/// A pose as written in TOML: `{ translation = [x, y, z], rotation_xyzw = [x, y, z, w] }`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseToml {
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl PoseToml {
    /// The checked pose.
    pub fn to_pose(&self) -> Result<Pose, String> {
        pose_from_parts(self.translation, self.rotation_xyzw)
    }
}

impl From<&Pose> for PoseToml {
    fn from(pose: &Pose) -> Self {
        let t = pose.translation.vector;
        Self { translation: [t.x, t.y, t.z], rotation_xyzw: rotation_xyzw(pose) }
    }
}

/// A rectified pinhole camera, intrinsics in pixels; camera axes x right, y down, z forward.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeCamera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Points closer than this in front of the camera are treated as behind it.
pub const MIN_DEPTH_M: f64 = 1e-3;

impl PinholeCamera {
    /// Checks the intrinsics are usable, naming the bad field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.width == 0 || self.height == 0 {
            return Err(("width", format!("image size must be positive, found {}×{}", self.width, self.height)));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err((name, format!("focal length must be positive and finite, found {v}")));
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err((name, format!("principal point must be finite, found {v}")));
            }
        }
        Ok(())
    }

    /// The same camera at another resolution: intrinsics scaled per axis.
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let (sx, sy) = (f64::from(width) / f64::from(self.width), f64::from(height) / f64::from(self.height));
        Self { width, height, fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy }
    }

    /// Projects a point in the camera frame to pixel coordinates (continuous; pixel
    /// (0, 0) covers [0, 1)²). `None` when the point is behind the camera.
    pub fn project(&self, p_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if p_in_camera.z < MIN_DEPTH_M {
            return None;
        }
        Some(Point2::new(
            self.fx * p_in_camera.x / p_in_camera.z + self.cx,
            self.fy * p_in_camera.y / p_in_camera.z + self.cy,
        ))
    }

    /// Whether a continuous pixel coordinate falls on the image.
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= 0.0 && pixel.y >= 0.0 && pixel.x < f64::from(self.width) && pixel.y < f64::from(self.height)
    }

    /// The ray direction, in the camera frame, through a continuous pixel coordinate.
    pub fn ray(&self, pixel: &Point2<f64>) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optical_frame_quaternion_maps_camera_forward_to_base_forward() {
        // The walk format's example base_from_camera rotation.
        let base_from_camera = pose_from_parts([0.0; 3], [-0.5, 0.5, -0.5, 0.5]).unwrap();
        let forward = base_from_camera.rotation * nalgebra::Vector3::z();
        let right = base_from_camera.rotation * nalgebra::Vector3::x();
        let down = base_from_camera.rotation * nalgebra::Vector3::y();
        assert!((forward - nalgebra::Vector3::x()).norm() < 1e-12);
        assert!((right + nalgebra::Vector3::y()).norm() < 1e-12);
        assert!((down + nalgebra::Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn matrices_give_their_pose_and_non_rigid_ones_are_refused() {
        let pose = pose_from_parts([1.0, -2.0, 0.5], [0.0, 0.0, 0.6, 0.8]).unwrap();
        let m = pose.to_homogeneous();
        let rows: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]));
        let back = pose_from_matrix(&rows).unwrap();
        assert!((back.to_homogeneous() - m).abs().max() < 1e-12);
        let mut scaled = rows;
        scaled[0][0] *= 1.1;
        assert!(pose_from_matrix(&scaled).unwrap_err().contains("rotation"));
        let mut mirrored = rows;
        for row in mirrored.iter_mut().take(3) {
            row[2] = -row[2];
        }
        assert!(pose_from_matrix(&mirrored).unwrap_err().contains("determinant"));
        let mut projective = rows;
        projective[3][0] = 0.1;
        assert!(pose_from_matrix(&projective).unwrap_err().contains("last row"));
        let mut nan = rows;
        nan[1][3] = f64::NAN;
        assert!(pose_from_matrix(&nan).unwrap_err().contains("finite"));
    }

    #[test]
    fn bad_quaternions_are_refused() {
        assert!(pose_from_parts([0.0; 3], [0.0, 0.0, 0.0, 2.0]).unwrap_err().contains("unit norm"));
        assert!(pose_from_parts([0.0; 3], [f64::NAN, 0.0, 0.0, 1.0]).unwrap_err().contains("finite"));
        assert!(pose_from_parts([f64::INFINITY, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).is_err());
    }

    #[test]
    fn projection_of_known_points() {
        let camera = PinholeCamera { width: 320, height: 240, fx: 200.0, fy: 200.0, cx: 160.0, cy: 120.0 };
        let p = camera.project(&Point3::new(1.0, -0.5, 4.0)).unwrap();
        assert_eq!(p, Point2::new(210.0, 95.0));
        assert!(camera.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(camera.contains(&Point2::new(0.0, 0.0)));
        assert!(!camera.contains(&Point2::new(320.0, 10.0)));
    }
}

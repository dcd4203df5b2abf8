//! Camera calibration from a CameraInfo message, a ROS camera-calibration YAML file or
//! values in the import TOML, and the undistortion that turns a recorded image into the
//! pinhole image a walk holds (the same camera matrix, distortion removed, as
//! OpenCV's `undistort` with the original K). Models: `plumb_bob` (and its 8-term
//! `rational_polynomial` form with the extra terms zero), `equidistant` (fisheye).

use std::path::Path;

use imost_core::{Error, PinholeCamera, Result, RgbImage};

use crate::messages::CameraInfo;

/// How the lens bends rays.
#[derive(Debug, Clone, PartialEq)]
pub enum Distortion {
    None,
    /// Brown–Conrady: k1, k2, p1, p2, k3.
    PlumbBob([f64; 5]),
    /// Kannala–Brandt fisheye: k1..k4 on the angle.
    Equidistant([f64; 4]),
}

/// A calibrated camera as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
}

impl Calibration {
    /// The model named `model` with coefficients `d`, refusing unknown models and
    /// coefficient counts that do not fit.
    pub fn distortion(model: &str, d: &[f64]) -> Result<Distortion, String> {
        if let Some(bad) = d.iter().find(|v| !v.is_finite()) {
            return Err(format!("distortion coefficient {bad} is not finite"));
        }
        let take = |n: usize| -> Vec<f64> { (0..n).map(|i| d.get(i).copied().unwrap_or(0.0)).collect() };
        match model {
            _ if d.iter().all(|&v| v == 0.0) => Ok(Distortion::None),
            "plumb_bob" | "rational_polynomial" if d.len() <= 5 || d[5..].iter().all(|&v| v == 0.0) => {
                let c = take(5);
                Ok(Distortion::PlumbBob([c[0], c[1], c[2], c[3], c[4]]))
            }
            "equidistant" | "fisheye" | "kannala_brandt" if d.len() <= 4 => {
                let c = take(4);
                Ok(Distortion::Equidistant([c[0], c[1], c[2], c[3]]))
            }
            "" | "none" => Ok(Distortion::None),
            other => Err(format!(
                "distortion model `{other}` with {} coefficients is not supported (plumb_bob, equidistant)",
                d.len()
            )),
        }
    }

    /// From a CameraInfo message.
    pub fn from_camera_info(info: &CameraInfo) -> Result<Self, String> {
        Self::checked(Self {
            width: info.width,
            height: info.height,
            fx: info.k[0],
            fy: info.k[4],
            cx: info.k[2],
            cy: info.k[5],
            distortion: Self::distortion(&info.distortion_model, &info.d)?,
        })
    }

    /// From a ROS camera-calibration YAML file (`camera_calibration`'s output).
    pub fn from_yaml_file(path: &Path) -> Result<Self> {
        #[derive(serde::Deserialize)]
        struct Matrix {
            data: Vec<f64>,
        }
        #[derive(serde::Deserialize)]
        struct Yaml {
            image_width: u32,
            image_height: u32,
            camera_matrix: Matrix,
            #[serde(default)]
            distortion_model: String,
            distortion_coefficients: Option<Matrix>,
        }
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let yaml: Yaml = serde_norway::from_str(&text).map_err(|e| Error::parse(path, None, None, e.to_string()))?;
        let k = &yaml.camera_matrix.data;
        if k.len() != 9 {
            return Err(Error::parse(
                path,
                None,
                Some("camera_matrix"),
                format!("expected 9 values, found {}", k.len()),
            ));
        }
        let d = yaml.distortion_coefficients.map(|m| m.data).unwrap_or_default();
        let distortion = Self::distortion(&yaml.distortion_model, &d)
            .map_err(|m| Error::parse(path, None, Some("distortion_coefficients"), m))?;
        Self::checked(Self {
            width: yaml.image_width,
            height: yaml.image_height,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            distortion,
        })
        .map_err(|m| Error::parse(path, None, Some("camera_matrix"), m))
    }

    /// Refuses sizes of zero and non-finite or non-positive focal lengths.
    pub fn checked(self) -> Result<Self, String> {
        self.pinhole().validate().map_err(|(key, message)| format!("{key}: {message}"))?;
        Ok(self)
    }

    /// The undistorted camera: same matrix, no distortion. ROS (like OpenCV) puts pixel
    /// centres on integers; imost's pixel (0, 0) covers [0, 1)², hence the half pixel.
    pub fn pinhole(&self) -> PinholeCamera {
        PinholeCamera {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx + 0.5,
            cy: self.cy + 0.5,
        }
    }

    /// Where the ray through normalised pinhole coordinates (x, y) lands on the recorded
    /// (distorted) image, in normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match &self.distortion {
            Distortion::None => (x, y),
            Distortion::PlumbBob([k1, k2, p1, p2, k3]) => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                (
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                )
            }
            Distortion::Equidistant([k1, k2, k3, k4]) => {
                let r = (x * x + y * y).sqrt();
                if r < 1e-12 {
                    return (x, y);
                }
                let theta = r.atan();
                let t2 = theta * theta;
                let theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                (x * theta_d / r, y * theta_d / r)
            }
        }
    }

    /// `image` with the distortion removed (bilinear; rays that land outside it are
    /// black). Refuses an image whose size is not the calibration's.
    pub fn undistort(&self, image: &RgbImage) -> Result<RgbImage, String> {
        if image.dimensions() != (self.width, self.height) {
            return Err(format!(
                "image is {}×{}, the calibration is for {}×{}",
                image.width(),
                image.height(),
                self.width,
                self.height
            ));
        }
        if self.distortion == Distortion::None {
            return Ok(image.clone());
        }
        Ok(RgbImage::from_fn(self.width, self.height, |u, v| {
            let (x, y) = ((f64::from(u) - self.cx) / self.fx, (f64::from(v) - self.cy) / self.fy);
            let (xd, yd) = self.distort(x, y);
            image::Rgb(bilinear(image, self.fx * xd + self.cx, self.fy * yd + self.cy))
        }))
    }
}

/// Bilinear sample at pixel coordinates (centres on integers); black outside.
fn bilinear(image: &RgbImage, x: f64, y: f64) -> [u8; 3] {
    let (w, h) = (f64::from(image.width()), f64::from(image.height()));
    if !(x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return [0; 3];
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as u32, y0 as u32);
    let (x1, y1) = ((x0 + 1).min(image.width() - 1), (y0 + 1).min(image.height() - 1));
    let mut out = [0u8; 3];
    for (c, value) in out.iter_mut().enumerate() {
        let p = |x: u32, y: u32| f64::from(image.get_pixel(x, y).0[c]);
        let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
        let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
        *value = (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(distortion: Distortion) -> Calibration {
        Calibration { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 31.5, cy: 23.5, distortion }
    }

    #[test]
    fn undistortion_straightens_a_line_the_lens_bent() {
        // Render what a barrel-distorted lens records of a straight vertical line at
        // normalised x = 0.4, then undistort it: the line is straight again.
        let lens = Calibration {
            width: 128,
            height: 96,
            fx: 100.0,
            fy: 100.0,
            cx: 63.5,
            cy: 47.5,
            ..camera(Distortion::PlumbBob([-0.3, 0.1, 0.0, 0.0, 0.0]))
        };
        let recorded = RgbImage::from_fn(128, 96, |u, v| {
            // Invert the distortion numerically for this recorded pixel's ray.
            let (xd, yd) = ((f64::from(u) - lens.cx) / lens.fx, (f64::from(v) - lens.cy) / lens.fy);
            let (mut x, mut y) = (xd, yd);
            for _ in 0..50 {
                let (dx, dy) = lens.distort(x, y);
                x += xd - dx;
                y += yd - dy;
            }
            image::Rgb(if (x - 0.4).abs() < 0.03 { [255; 3] } else { [0; 3] })
        });
        // In the recording the line is bent: its column differs between top and middle.
        // The line's centre on row v: the mean column of its bright pixels.
        let column_of = |image: &RgbImage, v: u32| {
            let bright: Vec<f64> = (0..128).filter(|&u| image.get_pixel(u, v).0[0] > 127).map(f64::from).collect();
            bright.iter().sum::<f64>() / bright.len() as f64
        };
        assert!((column_of(&recorded, 2) - column_of(&recorded, 48)).abs() > 2.0, "the lens bends the line");
        let straight = lens.undistort(&recorded).unwrap();
        let expected = 0.4 * 100.0 + 63.5;
        for v in [8, 24, 48, 72, 88] {
            let column = column_of(&straight, v);
            assert!((column - expected).abs() <= 0.75, "row {v}: column {column}, expected {expected}");
        }
    }

    #[test]
    fn models_and_files_are_read_and_bad_ones_refused() {
        assert_eq!(Calibration::distortion("plumb_bob", &[0.0; 5]), Ok(Distortion::None));
        assert!(matches!(
            Calibration::distortion("equidistant", &[0.1, 0.0, 0.0, 0.0]),
            Ok(Distortion::Equidistant(_))
        ));
        assert!(Calibration::distortion("rational_polynomial", &[0.1, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0]).is_err());
        assert!(Calibration::distortion("plumb_bob", &[f64::NAN]).unwrap_err().contains("not finite"));
        let identity = camera(Distortion::None);
        let image = RgbImage::from_pixel(64, 48, image::Rgb([1, 2, 3]));
        assert_eq!(identity.undistort(&image).unwrap(), image);
        assert!(identity.undistort(&RgbImage::new(10, 10)).unwrap_err().contains("calibration is for 64×48"));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.yaml");
        std::fs::write(&path, "image_width: 4\nimage_height: 3\ncamera_matrix: {rows: 3, cols: 3, data: [1, 0]}\n")
            .unwrap();
        let error = Calibration::from_yaml_file(&path).unwrap_err().to_string();
        assert!(
            error.contains("bad.yaml") && error.contains("camera_matrix") && error.contains("expected 9"),
            "{error}"
        );
    }
}

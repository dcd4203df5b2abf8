//! Procedural ground materials: band-limited value noise, bricks and tiles, coloured.

/// How a material's texture is laid out.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// Fractal value noise (lawn, gravel, bushes, water, ...).
    Noise,
    /// Running-bond bricks with mortar.
    Bricks,
    /// Square tiles with grout.
    Tiles,
}

/// A ground material.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Material {
    pub name: String,
    /// Mean colour, sRGB in [0, 1].
    pub colour: [f32; 3],
    /// Second colour the texture varies towards.
    pub accent: [f32; 3],
    /// Size of the largest texture feature, metres.
    pub scale_m: f32,
    pub pattern: Pattern,
    pub traversable: bool,
}

impl Material {
    /// The colour at ground point (x, y); `footprint_m` is the pixel's size on the
    /// ground, and detail finer than it is faded out (analytic band-limiting, so distant
    /// ground does not alias).
    pub fn shade(&self, x: f64, y: f64, footprint_m: f64, seed: u32) -> [f32; 3] {
        let noise = fbm(x, y, f64::from(self.scale_m), footprint_m, seed);
        let t = match self.pattern {
            Pattern::Noise => noise,
            Pattern::Bricks => {
                let (w, h) = (f64::from(self.scale_m), 0.5 * f64::from(self.scale_m));
                let row = (y / h).floor();
                let shifted = x / w + 0.5 * (row.rem_euclid(2.0));
                let (fx, fy) = (shifted.fract().abs(), (y / h).rem_euclid(1.0));
                let mortar = 0.08;
                let brick_tone = hash2(shifted.floor() as i64, row as i64, seed ^ 0x5bd1) as f64;
                let is_mortar = fx < mortar || fy < mortar * 2.0;
                let base = if is_mortar { 1.0 } else { 0.25 * brick_tone };
                fade(base, 0.5, footprint_m, h * mortar) * 0.8 + 0.2 * noise
            }
            Pattern::Tiles => {
                let s = f64::from(self.scale_m);
                let (fx, fy) = ((x / s).rem_euclid(1.0), (y / s).rem_euclid(1.0));
                let grout = 0.04;
                let tone = hash2((x / s).floor() as i64, (y / s).floor() as i64, seed ^ 0x1f3a) as f64;
                let base = if fx < grout || fy < grout { 1.0 } else { 0.15 * tone };
                fade(base, 0.3, footprint_m, s * grout) * 0.85 + 0.15 * noise
            }
        } as f32;
        std::array::from_fn(|c| self.colour[c] + (self.accent[c] - self.colour[c]) * t)
    }
}

/// Blends `value` towards its mean `mean` as the pixel footprint outgrows `feature_m`.
fn fade(value: f64, mean: f64, footprint_m: f64, feature_m: f64) -> f64 {
    let keep = (1.0 - (footprint_m / feature_m - 0.5)).clamp(0.0, 1.0);
    mean + (value - mean) * keep
}

/// Four octaves of value noise in [0, 1] starting at wavelength `scale_m`; octaves whose
/// wavelength is below two pixel footprints fade to their mean.
fn fbm(x: f64, y: f64, scale_m: f64, footprint_m: f64, seed: u32) -> f64 {
    let (mut sum, mut norm, mut wavelength, mut amplitude) = (0.0, 0.0, scale_m, 1.0);
    for octave in 0..4u32 {
        let value = value_noise(x / wavelength, y / wavelength, seed.wrapping_add(octave * 7919));
        sum += amplitude * fade(value, 0.5, footprint_m, 0.5 * wavelength);
        norm += amplitude;
        wavelength *= 0.5;
        amplitude *= 0.6;
    }
    sum / norm
}

fn value_noise(x: f64, y: f64, seed: u32) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let v = |dx: i64, dy: i64| f64::from(hash2(ix + dx, iy + dy, seed));
    let top = v(0, 0) + (v(1, 0) - v(0, 0)) * sx;
    let bottom = v(0, 1) + (v(1, 1) - v(0, 1)) * sx;
    top + (bottom - top) * sy
}

/// A hash of a lattice point to [0, 1).
pub fn hash2(x: i64, y: i64, seed: u32) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (y as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
        ^ u64::from(seed);
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    ((h >> 40) as f32) / (1u64 << 24) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_bounded_and_band_limited() {
        let m = Material {
            name: "gravel".into(),
            colour: [0.5, 0.5, 0.5],
            accent: [0.9, 0.9, 0.9],
            scale_m: 0.2,
            pattern: Pattern::Noise,
            traversable: true,
        };
        let a = m.shade(1.234, -5.0, 0.001, 3);
        assert_eq!(a, m.shade(1.234, -5.0, 0.001, 3));
        assert!(a.iter().all(|c| (0.5..=0.9).contains(c)));
        // Seen from very far, texture fades to the mean colour.
        let far: Vec<[f32; 3]> = (0..20).map(|i| m.shade(f64::from(i) * 0.37, 0.0, 10.0, 3)).collect();
        assert!(far.iter().all(|c| (c[0] - 0.7).abs() < 1e-3), "{far:?}");
    }
}

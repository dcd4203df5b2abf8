//! Greyscale textures with mip-maps: photographs decoded from PNG/JPEG and procedural
//! patterns, sampled trilinearly with mirrored repeat (so non-tileable photographs tile
//! without seams) at the level that matches a pixel's footprint, so distant ground does
//! not alias.

use imost_core::{Error, Result};

use crate::noise::{hash2, tileable_value_noise};

/// Side of every texture's finest level, texels.
pub const TEXTURE_SIZE: usize = 256;

/// A square greyscale texture in [0, 1] with its mip chain (finest first).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    levels: Vec<Vec<f32>>,
}

impl Texture {
    /// Builds the mip chain from a `TEXTURE_SIZE`² base level.
    fn from_base(base: Vec<f32>) -> Self {
        let mut levels = vec![base];
        let mut size = TEXTURE_SIZE;
        while size > 1 {
            let half = size / 2;
            let prev = &levels[levels.len() - 1];
            let mut next = vec![0.0; half * half];
            for y in 0..half {
                for x in 0..half {
                    let at = |dx: usize, dy: usize| prev[(2 * y + dy) * size + 2 * x + dx];
                    next[y * half + x] = 0.25 * (at(0, 0) + at(1, 0) + at(0, 1) + at(1, 1));
                }
            }
            levels.push(next);
            size = half;
        }
        Self { levels }
    }

    /// Decodes an image file's bytes (any size, any colour type) into a texture:
    /// luminance, resampled to `TEXTURE_SIZE`², contrast-normalised to [0, 1].
    pub fn decode(bytes: &[u8], name: &str) -> Result<Self> {
        let image = imost_core::image::load_from_memory(bytes)
            .map_err(|e| Error::InvalidInput(format!("texture `{name}`: cannot decode: {e}")))?
            .to_luma32f();
        let (w, h) = (image.width() as usize, image.height() as usize);
        if w < 8 || h < 8 {
            return Err(Error::InvalidInput(format!("texture `{name}` is {w}×{h}; at least 8×8 is needed")));
        }
        let src = image.as_raw();
        // Area-average resampling of the largest centred square.
        let side = w.min(h);
        let (x0, y0) = ((w - side) / 2, (h - side) / 2);
        let mut base = vec![0.0; TEXTURE_SIZE * TEXTURE_SIZE];
        let scale = side as f64 / TEXTURE_SIZE as f64;
        for y in 0..TEXTURE_SIZE {
            for x in 0..TEXTURE_SIZE {
                let (sx0, sy0) = ((x as f64 * scale) as usize, (y as f64 * scale) as usize);
                let (sx1, sy1) = (
                    (((x + 1) as f64 * scale) as usize).max(sx0 + 1),
                    (((y + 1) as f64 * scale) as usize).max(sy0 + 1),
                );
                let mut sum = 0.0;
                for sy in sy0..sy1.min(side) {
                    for sx in sx0..sx1.min(side) {
                        sum += src[(y0 + sy) * w + x0 + sx];
                    }
                }
                base[y * TEXTURE_SIZE + x] = sum / ((sx1 - sx0) * (sy1 - sy0)) as f32;
            }
        }
        normalise(&mut base);
        Ok(Self::from_base(base))
    }

    /// Value at texture coordinates (u, v) (1.0 = one texture width), for a pixel that
    /// covers `texels_per_pixel` texels of the finest level.
    pub fn sample(&self, u: f64, v: f64, texels_per_pixel: f64) -> f32 {
        let max_level = (self.levels.len() - 1) as f64;
        let level = texels_per_pixel.max(1.0).log2().clamp(0.0, max_level);
        let lower = level.floor() as usize;
        let t = (level - lower as f64) as f32;
        let a = self.bilinear(lower, u, v);
        if t <= 0.0 || lower + 1 >= self.levels.len() {
            return a;
        }
        a + (self.bilinear(lower + 1, u, v) - a) * t
    }

    fn bilinear(&self, level: usize, u: f64, v: f64) -> f32 {
        let size = TEXTURE_SIZE >> level;
        let texels = &self.levels[level];
        let (x, y) = (u * size as f64 - 0.5, v * size as f64 - 0.5);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let at = |xi: f64, yi: f64| texels[mirror(yi as i64, size) * size + mirror(xi as i64, size)];
        let top = at(x0, y0) + (at(x0 + 1.0, y0) - at(x0, y0)) * fx;
        let bottom = at(x0, y0 + 1.0) + (at(x0 + 1.0, y0 + 1.0) - at(x0, y0 + 1.0)) * fx;
        top + (bottom - top) * fy
    }

    /// Mean of the texture (its coarsest level).
    pub fn mean(&self) -> f32 {
        self.levels[self.levels.len() - 1][0]
    }
}

/// Mirrored-repeat addressing: … 2 1 0 | 0 1 2 … n−1 | n−1 … .
fn mirror(i: i64, size: usize) -> usize {
    let n = size as i64;
    let m = i.rem_euclid(2 * n);
    (if m >= n { 2 * n - 1 - m } else { m }) as usize
}

/// Stretches values to [0, 1] by their 1st and 99th percentiles.
fn normalise(values: &mut [f32]) {
    let mut sorted = values.to_vec();
    sorted.sort_by(f32::total_cmp);
    let lo = sorted[sorted.len() / 100];
    let hi = sorted[sorted.len() * 99 / 100];
    let range = (hi - lo).max(1e-6);
    values.iter_mut().for_each(|v| *v = ((*v - lo) / range).clamp(0.0, 1.0));
}

/// The procedural textures, by name.
pub fn procedural(name: &str) -> Option<Texture> {
    let n = TEXTURE_SIZE;
    let base: Vec<f32> = match name {
        "noise_fine" => (0..n * n).map(|i| tileable_value_noise(i % n, i / n, n, 32, 4, 11)).collect(),
        "noise_coarse" => (0..n * n).map(|i| tileable_value_noise(i % n, i / n, n, 4, 5, 23)).collect(),
        "carpet" => (0..n * n)
            .map(|i| {
                0.6 * tileable_value_noise(i % n, i / n, n, 64, 2, 5)
                    + 0.4 * tileable_value_noise(i % n, i / n, n, 8, 3, 6)
            })
            .collect(),
        "tiles" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let cell = n / 4;
                let grout = x % cell < 3 || y % cell < 3;
                let tone = hash2((x / cell) as i64, (y / cell) as i64, 91);
                if grout { 0.15 } else { 0.6 + 0.25 * tone + 0.15 * tileable_value_noise(x, y, n, 16, 3, 9) }
            })
            .collect(),
        "planks" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let width = n / 8;
                let plank = y / width;
                let seam_x = (hash2(plank as i64, 0, 17) * n as f32) as usize;
                let seam = y % width < 2 || (x + n - seam_x) % n < 2;
                let grain = tileable_value_noise(x, y * 8 % n, n, 4, 3, 31 + plank as u32);
                if seam { 0.1 } else { 0.35 + 0.3 * hash2(plank as i64, 1, 17) + 0.35 * grain }
            })
            .collect(),
        "ripples" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let wave = (std::f32::consts::TAU
                    * (y as f32 / n as f32 * 6.0 + 0.3 * tileable_value_noise(x, y, n, 4, 2, 3)))
                .sin();
                0.5 + 0.35 * wave + 0.15 * tileable_value_noise(x, y, n, 16, 2, 4)
            })
            .collect(),
        // Two-tone squares, offset by half a cell so that mirrored repeat continues the
        // checkerboard across texture edges.
        "checker" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let cell = n / 4;
                let parity = ((x + cell / 2) / cell + (y + cell / 2) / cell) % 2;
                0.2 + 0.6 * parity as f32 + 0.2 * tileable_value_noise(x, y, n, 32, 2, 51)
            })
            .collect(),
        "checker_grout" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let cell = n / 4;
                let grout = (x + cell / 2) % cell < 2 || (y + cell / 2) % cell < 2;
                let parity = ((x + cell / 2) / cell + (y + cell / 2) / cell) % 2;
                if grout { 0.5 } else { 0.1 + 0.8 * parity as f32 + 0.1 * tileable_value_noise(x, y, n, 16, 3, 53) }
            })
            .collect(),
        // Grass blades: fine noise across, stretched four times along.
        "blades" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                0.6 * tileable_value_noise(x, y / 4, n, 64, 2, 41) + 0.4 * tileable_value_noise(x, y, n, 8, 3, 42)
            })
            .collect(),
        // Rounded stones with dark gaps: the distance between the two nearest of 8×8
        // jittered seeds (a Voronoi border), each stone its own tone.
        "cobbles" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let cells = 8usize;
                let size = (n / cells) as f64;
                let (cx, cy) = (x / (n / cells), y / (n / cells));
                let (mut f1, mut f2, mut tone) = (f64::INFINITY, f64::INFINITY, 0.0f32);
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (gx, gy) = (cx as i64 + dx, cy as i64 + dy);
                        let (wx, wy) = (gx.rem_euclid(cells as i64), gy.rem_euclid(cells as i64));
                        let px = (gx as f64 + 0.2 + 0.6 * f64::from(hash2(wx, wy, 61))) * size;
                        let py = (gy as f64 + 0.2 + 0.6 * f64::from(hash2(wx, wy, 62))) * size;
                        let d = (px - x as f64).hypot(py - y as f64);
                        if d < f1 {
                            (f2, f1, tone) = (f1, d, hash2(wx, wy, 63));
                        } else if d < f2 {
                            f2 = d;
                        }
                    }
                }
                let border = ((f2 - f1) / 3.0).min(1.0) as f32;
                border * (0.45 + 0.4 * tone + 0.15 * tileable_value_noise(x, y, n, 32, 2, 64))
            })
            .collect(),
        // Fallen leaves: contrasting blobs over a mottled ground.
        "leaves" => (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let blob = ((tileable_value_noise(x, y, n, 24, 3, 77) - 0.5) * 3.0 + 0.5).clamp(0.0, 1.0);
                0.7 * blob + 0.3 * tileable_value_noise(x, y, n, 6, 2, 78)
            })
            .collect(),
        _ => return None,
    };
    let mut base = base;
    normalise(&mut base);
    Some(Texture::from_base(base))
}

/// Names of the procedural textures.
pub const PROCEDURAL: [&str; 11] = [
    "blades",
    "carpet",
    "checker",
    "checker_grout",
    "cobbles",
    "leaves",
    "noise_coarse",
    "noise_fine",
    "planks",
    "ripples",
    "tiles",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mip_chain_averages_and_far_samples_tend_to_the_mean() {
        let texture = procedural("tiles").unwrap();
        assert_eq!(texture.levels.len(), 9);
        let mean = texture.levels[0].iter().sum::<f32>() / (TEXTURE_SIZE * TEXTURE_SIZE) as f32;
        assert!((texture.mean() - mean).abs() < 1e-4);
        let far: Vec<f32> = (0..10).map(|i| texture.sample(f64::from(i) * 0.173, 0.41, 1e6)).collect();
        assert!(far.iter().all(|v| (v - mean).abs() < 1e-4), "{far:?}");
        // Close up the texture varies.
        let near: Vec<f32> = (0..50).map(|i| texture.sample(f64::from(i) * 0.0173, 0.41, 1.0)).collect();
        let spread = near.iter().cloned().fold(f32::MIN, f32::max) - near.iter().cloned().fold(f32::MAX, f32::min);
        assert!(spread > 0.3, "{spread}");
    }

    #[test]
    fn every_procedural_texture_spans_its_range_and_the_checker_alternates() {
        for name in PROCEDURAL {
            let texture = procedural(name).unwrap();
            let base = &texture.levels[0];
            let (lo, hi) = base.iter().fold((f32::MAX, f32::MIN), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
            assert!(lo < 0.05 && hi > 0.95, "{name}: {lo}..{hi}");
        }
        // Cell centres one cell apart differ in tone, also across the mirrored edge.
        let checker = procedural("checker").unwrap();
        let at = |u: f64, v: f64| checker.sample(u, v, 1.0);
        let pairs: [((f64, f64), (f64, f64)); 3] =
            [((0.25, 0.25), (0.5, 0.25)), ((1.0, 0.5), (1.25, 0.5)), ((0.25, 0.25), (0.5, 0.5))];
        for (a, b) in pairs {
            let same_parity = ((a.0 * 4.0 + 0.5).floor() + (a.1 * 4.0 + 0.5).floor()) as i64 % 2
                == ((b.0 * 4.0 + 0.5).floor() + (b.1 * 4.0 + 0.5).floor()) as i64 % 2;
            let (va, vb) = (at(a.0, a.1), at(b.0, b.1));
            assert_eq!((va - vb).abs() < 0.3, same_parity, "{a:?} {va} against {b:?} {vb}");
        }
    }

    #[test]
    fn mirrored_repeat_is_continuous_at_the_tile_edge() {
        assert_eq!(mirror(-1, 4), 0);
        assert_eq!(mirror(4, 4), 3);
        assert_eq!(mirror(8, 4), 0);
        let texture = procedural("noise_fine").unwrap();
        let (a, b) = (texture.sample(0.9999, 0.3, 1.0), texture.sample(1.0001, 0.3, 1.0));
        assert!((a - b).abs() < 0.02);
    }

    #[test]
    fn shipped_photographs_decode() {
        for name in ["brick", "grass", "gravel"] {
            let bytes = crate::library::shipped_texture_bytes(name).unwrap();
            let texture = Texture::decode(bytes, name).unwrap();
            assert!((0.2..0.8).contains(&texture.mean()), "{name}: mean {}", texture.mean());
        }
        assert!(Texture::decode(b"not an image", "x").is_err());
    }
}

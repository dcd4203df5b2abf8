//! Deterministic hashing and value noise, the randomness of the renderer.

/// A hash of a lattice point to [0, 1).
pub fn hash2(x: i64, y: i64, seed: u32) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (y as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
        ^ u64::from(seed).wrapping_mul(0x1656_67b1_9e37_79f9);
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    ((h >> 40) as f32) / (1u64 << 24) as f32
}

/// Smooth value noise in [0, 1] at continuous (x, y), lattice spacing 1.
pub fn value_noise(x: f64, y: f64, seed: u32) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let v = |dx: i64, dy: i64| hash2(ix + dx, iy + dy, seed);
    let top = v(0, 0) + (v(1, 0) - v(0, 0)) * sx;
    let bottom = v(0, 1) + (v(1, 1) - v(0, 1)) * sx;
    top + (bottom - top) * sy
}

/// Tileable fractal value noise on an `size`² grid: `cells` lattice cells across at
/// the first octave, doubling per octave, amplitudes halving.
pub fn tileable_value_noise(x: usize, y: usize, size: usize, cells: usize, octaves: u32, seed: u32) -> f32 {
    let (mut sum, mut norm, mut amplitude, mut period) = (0.0, 0.0, 1.0, cells.max(1));
    for octave in 0..octaves {
        let fx = x as f64 * period as f64 / size as f64;
        let fy = y as f64 * period as f64 / size as f64;
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (tx, ty) = ((fx - fx.floor()) as f32, (fy - fy.floor()) as f32);
        let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
        let seed = seed.wrapping_add(octave * 1013);
        let v = |i: usize, j: usize| hash2((i % period) as i64, (j % period) as i64, seed);
        let top = v(x0, y0) + (v(x0 + 1, y0) - v(x0, y0)) * sx;
        let bottom = v(x0, y0 + 1) + (v(x0 + 1, y0 + 1) - v(x0, y0 + 1)) * sx;
        sum += amplitude * (top + (bottom - top) * sy);
        norm += amplitude;
        amplitude *= 0.5;
        period *= 2;
    }
    sum / norm
}

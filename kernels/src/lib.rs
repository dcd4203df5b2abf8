//! The CPU kernels the native learners and HED share: a matrix product split over the
//! threads of the current rayon pool (`gemm`, and `gemm_thin` for the learners' thin
//! shapes, without packing), its bias-filled C, and the way into that pool for work that
//! calls it.
//!
//! C's rows (or its columns, when it has more columns than rows) are cut into one piece
//! per thread and each piece is one call of ndarray's product (matrixmultiply's packed
//! AVX2/AVX-512 kernels) on its own thread. Every element of C is still the same sum
//! over K in the same order, so the result is bit for bit that of one thread, on any
//! number of cores: the seeds' figures do not depend on the machine. The pool is the
//! caller's: the online loop's learner runs in a one-thread pool of its own, so there
//! it is a plain product, and `RAYON_NUM_THREADS=1` (set per run by `cargo xtask
//! ablate`) keeps parallel runs from oversubscribing the cores.

use ndarray::linalg::general_mat_mul;
use ndarray::{Array2, ArrayView2, ArrayViewMut2, Axis};

mod thin;

/// Below this many multiply-adds (about 100 µs of one core without packing) a piece is
/// not worth another thread: waking a parked rayon worker costs tens of microseconds on
/// this virtual machine (`futex_wake` was a seventh of the VAE's step at a million), and
/// at this size the VAE's step at d = 32, all of whose products fall under it, took 0.8
/// of the time (8.0–9.8 ms against 10.2–12.3, interleaved).
const MIN_PIECE_WORK: usize = 1 << 23;

/// Runs `f` on a thread of the current rayon pool and waits for it (on the caller's own
/// thread when that is one already). A caller outside the pool that splits products
/// between stretches of serial work leaves the pool's threads spinning for work beside
/// it, on the cores its serial work needs: the native WVN step (d = 32, 4096 pixels)
/// took 11.5 ms called from outside, 4.8 ms through this.
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| f())
}

/// An `[O, n]` array whose row o holds `bias[o]`: the C of W·x + b over columns x, to
/// which [`gemm`] with β = 1 adds the product. Filled row by row, each one contiguous.
pub fn bias_rows(bias: &[f32], columns: usize) -> Array2<f32> {
    let mut out = Array2::zeros((bias.len(), columns));
    for (mut row, &b) in out.rows_mut().into_iter().zip(bias) {
        row.fill(b);
    }
    out
}

/// C ← α·A·B + β·C, split over the current rayon pool's threads.
pub fn gemm(alpha: f32, a: ArrayView2<f32>, b: ArrayView2<f32>, beta: f32, c: ArrayViewMut2<f32>) {
    split(alpha, a, b, beta, c, pieces(&a, &b), Leaf::Packed);
}

/// [`gemm`] for products with a thin side, the learners' layers: without matrixmultiply's
/// packing where the shape and the CPU allow it (`thin`), the same bits either way.
pub fn gemm_thin(alpha: f32, a: ArrayView2<f32>, b: ArrayView2<f32>, beta: f32, c: ArrayViewMut2<f32>) {
    let unpacked = alpha == 1.0
        && (beta == 0.0 || beta == 1.0)
        && c.strides()[1] == 1
        && thin::suits(a.ncols(), b.ncols())
        && thin::available();
    let leaf = if unpacked { Leaf::Unpacked } else { Leaf::Packed };
    split(alpha, a, b, beta, c, pieces(&a, &b), leaf);
}

fn pieces(a: &ArrayView2<f32>, b: &ArrayView2<f32>) -> usize {
    let work = a.nrows() * a.ncols() * b.ncols();
    rayon::current_num_threads().min(work / MIN_PIECE_WORK).max(1)
}

/// Which product each piece runs.
#[derive(Clone, Copy)]
enum Leaf {
    /// matrixmultiply's.
    Packed,
    /// [`thin::product`] (α = 1, β ∈ {0, 1}, C's rows contiguous, checked by the caller).
    Unpacked,
}

fn split(
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    mut c: ArrayViewMut2<f32>,
    pieces: usize,
    leaf: Leaf,
) {
    let (rows, columns) = c.dim();
    if pieces <= 1 || (rows < 2 && columns < 2) {
        match leaf {
            Leaf::Packed => general_mat_mul(alpha, &a, &b, beta, &mut c),
            Leaf::Unpacked => thin::product(a, b, beta, c),
        }
        return;
    }
    let first = pieces / 2;
    // Each piece packs all of the operand it does not cut: cut the larger one.
    if rows >= columns {
        let at = rows * first / pieces;
        let (a_top, a_bottom) = a.split_at(Axis(0), at);
        let (c_top, c_bottom) = c.split_at(Axis(0), at);
        rayon::join(
            || split(alpha, a_top, b, beta, c_top, first, leaf),
            || split(alpha, a_bottom, b, beta, c_bottom, pieces - first, leaf),
        );
    } else {
        let at = columns * first / pieces;
        let (b_left, b_right) = b.split_at(Axis(1), at);
        let (c_left, c_right) = c.split_at(Axis(1), at);
        rayon::join(
            || split(alpha, a, b_left, beta, c_left, first, leaf),
            || split(alpha, a, b_right, beta, c_right, pieces - first, leaf),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, columns: usize, seed: usize) -> Array2<f32> {
        Array2::from_shape_fn((rows, columns), |(r, c)| (((r * 31 + c * 17 + seed) % 101) as f32 - 50.0) * 0.013)
    }

    /// Tall, wide, deep (K above the kernel's K block) and tiny products, on a pool of
    /// three threads, against one plain product: equal bit for bit.
    #[test]
    fn a_split_product_is_the_plain_product_bit_for_bit() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().expect("a pool");
        for (m, k, n) in [(4096, 32, 256), (1, 576, 50_000), (512, 4608, 784), (33, 300, 7), (3, 2, 1)] {
            let (a, b) = (matrix(m, k, 1), matrix(k, n, 2));
            let mut plain = matrix(m, n, 3);
            let mut split = plain.clone();
            general_mat_mul(0.5, &a, &b, 1.0, &mut plain);
            pool.install(|| gemm(0.5, a.view(), b.view(), 1.0, split.view_mut()));
            assert_eq!(plain, split, "{m} × {k} × {n}");
        }
    }

    /// The same through a transposed operand, as the backward pass's ∂W = ∂Yᵀ·X.
    #[test]
    fn transposed_operands_split_alike() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("a pool");
        let (grad, x) = (matrix(4096, 256, 4), matrix(4096, 32, 5));
        let mut plain = Array2::zeros((256, 32));
        let mut split = plain.clone();
        general_mat_mul(1.0, &grad.t(), &x, 1.0, &mut plain);
        pool.install(|| gemm(1.0, grad.t(), x.view(), 1.0, split.view_mut()));
        assert_eq!(plain, split);
    }

    /// The learners' products without packing equal matrixmultiply's bit for bit: tall,
    /// wide and tiny shapes, K within one block, across blocks and ragged, every edge
    /// tile, transposed and strided operands, β 0 and 1, alone and split over threads.
    #[test]
    fn thin_products_are_matrixmultiplys_bit_for_bit() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("a pool");
        let shapes = [
            (4096, 32, 64),
            (4096, 64, 32),
            (4096, 16, 1),
            (4096, 90, 64),
            (64, 4096, 32),
            (384, 4096, 64),
            (33, 300, 7),
            (5, 600, 90),
            (90, 17, 1024),
            (1, 3, 1),
            (7, 1000, 130),
            (3, 257, 17),
        ];
        for (m, k, n) in shapes {
            for beta in [0.0, 1.0] {
                // A plain and column-major (a k × m matrix's transpose, as ∂Yᵀ); B plain,
                // transposed (as Wᵀ) and a column slice of a wider matrix.
                let a_plain = matrix(m, k, 6);
                let a_t = matrix(k, m, 6);
                let b_plain = matrix(k, n, 7);
                let b_t = matrix(n, k, 7);
                let b_wide = matrix(k, n + 5, 7);
                let a_views = [a_plain.view(), a_t.t()];
                let b_views = [b_plain.view(), b_t.t(), b_wide.slice(ndarray::s![.., 2..n + 2])];
                for a in &a_views {
                    for b in &b_views {
                        let start = matrix(m, n, 8);
                        let mut plain = start.clone();
                        general_mat_mul(1.0, a, b, beta, &mut plain);
                        let mut thin = start.clone();
                        gemm_thin(1.0, a.view(), b.view(), beta, thin.view_mut());
                        assert_eq!(plain, thin, "{m} × {k} × {n}, β {beta}");
                        let mut split = start.clone();
                        pool.install(|| gemm_thin(1.0, a.view(), b.view(), beta, split.view_mut()));
                        assert_eq!(plain, split, "{m} × {k} × {n}, β {beta}, two threads");
                    }
                }
            }
        }
    }

    /// Where this CPU has AVX-512 the unpacked kernel is the one those products ran, so
    /// the test above compared it and not matrixmultiply with itself.
    #[test]
    fn the_unpacked_kernel_runs_where_the_cpu_has_avx512() {
        #[cfg(target_arch = "x86_64")]
        assert_eq!(thin::available(), is_x86_feature_detected!("avx512f"));
        let (a, b) = (matrix(40, 300, 1), matrix(300, 20, 2));
        let mut plain = Array2::zeros((40, 20));
        general_mat_mul(1.0, &a, &b, 0.0, &mut plain);
        let mut direct = Array2::from_elem((40, 20), f32::NAN);
        if thin::available() {
            thin::product(a.view(), b.view(), 0.0, direct.view_mut());
            assert_eq!(plain, direct, "β = 0 overwrites C, NaN included");
        }
    }
}

//! Products with a thin side (the learners' layers: 4096 pixels through 16–384 channels)
//! without packing. matrixmultiply copies A and B into panels before every product; when
//! C has few columns, or A few rows, that copy costs more than the multiply-adds (it was
//! a fifth of the VAE's step, more than the kernel itself). Here A is read in place, one
//! broadcast per row of a tile and step of K, and B in place when its rows are contiguous
//! (a copy of B otherwise, which is small on the learners' shapes).
//!
//! Every element of C is matrixmultiply's sum, bit for bit: its AVX-512 kernel starts
//! each block of [`KC`] terms of K from zero, adds the terms in order with fused
//! multiply-adds, and adds the block's sum into C (into β·C for the first block). This
//! module does the same, and only where the CPU has AVX-512, where matrixmultiply runs
//! that kernel (elsewhere `gemm_thin` is matrixmultiply's product).
//!
//! Unsafe, as matrixmultiply is: the kernels are `#[target_feature]` functions picked at
//! run time, and their inner loops read the views through raw pointers and strides,
//! which bounds checks would keep from vectorising.
#![allow(unsafe_code)]

use ndarray::{ArrayView2, ArrayViewMut2};

/// matrixmultiply's K block for f32 (`S_KC`, its default).
const KC: usize = 256;

/// Whether this CPU runs the kernel below (and matrixmultiply its AVX-512 kernel).
pub(crate) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether a product of this shape is one the kernels below do faster than packing: the
/// inner dimension or C's width is small enough that a tile's rows of B stay in L1/L2.
pub(crate) fn suits(k: usize, n: usize) -> bool {
    k <= 4 * KC || n <= 128
}

/// C ← A·B + β·C for β 0 or 1, C's rows contiguous. The caller checks [`available`].
pub(crate) fn product(a: ArrayView2<f32>, b: ArrayView2<f32>, beta: f32, mut c: ArrayViewMut2<f32>) {
    let (m, k) = a.dim();
    let n = b.ncols();
    debug_assert!(beta == 0.0 || beta == 1.0);
    debug_assert_eq!(c.strides()[1], 1);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if beta == 0.0 {
            c.fill(0.0);
        }
        return;
    }
    // B in place when its rows are contiguous, else copied row-major once.
    let packed: Vec<f32>;
    let (b_ptr, rsb) = if b.strides()[1] == 1 || n == 1 {
        (b.as_ptr(), b.strides()[0])
    } else {
        packed = b.iter().copied().collect();
        (packed.as_ptr(), n as isize)
    };
    let operands = Operands {
        a: a.as_ptr(),
        rsa: a.strides()[0],
        csa: a.strides()[1],
        b: b_ptr,
        rsb,
        c: c.as_mut_ptr(),
        rsc: c.strides()[0],
        m,
        k,
        n,
        beta_zero: beta == 0.0,
    };
    // SAFETY: the pointers and strides are those of the views, which outlive the call
    // (`packed` too); `available` was checked by the caller.
    unsafe {
        #[cfg(target_arch = "x86_64")]
        avx512::tiles(&operands);
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = operands;
            unreachable!("`available` is false off x86_64")
        }
    }
}

/// Raw views of the three matrices.
struct Operands {
    a: *const f32,
    rsa: isize,
    csa: isize,
    b: *const f32,
    rsb: isize,
    c: *mut f32,
    rsc: isize,
    m: usize,
    k: usize,
    n: usize,
    beta_zero: bool,
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{KC, Operands};

    /// C in bands of up to 64 columns (four 16-lane vectors, the last one masked), each
    /// band in tiles of as many rows as keep 24 of the 32 registers summing; one block of
    /// K at a time over all of C, so a block's rows of A and B stay in cache while every
    /// tile reads them (C is small where K is long: the weights' gradients).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn tiles(ops: &Operands) {
        let mut start = 0;
        while start < ops.k {
            let end = (start + KC).min(ops.k);
            let mut j = 0;
            while j < ops.n {
                let width = (ops.n - j).min(64);
                // SAFETY: the band lies in C.
                unsafe {
                    match width.div_ceil(16) {
                        4 => band::<6, 4>(ops, start..end, j, width),
                        3 => band::<8, 3>(ops, start..end, j, width),
                        2 => band::<12, 2>(ops, start..end, j, width),
                        _ => band::<24, 1>(ops, start..end, j, width),
                    }
                }
                j += width;
            }
            start = end;
        }
    }

    /// Columns j..j+width of C (width in (16·(V−1), 16·V]) over one block of K.
    #[inline(always)]
    unsafe fn band<const R: usize, const V: usize>(
        ops: &Operands,
        block: std::ops::Range<usize>,
        j: usize,
        width: usize,
    ) {
        let last = width - 16 * (V - 1);
        let mask: __mmask16 = if last >= 16 { !0 } else { (1u16 << last) - 1 };
        let mut i = 0;
        while i + R <= ops.m {
            // SAFETY: the tile lies in C.
            unsafe { tile::<R, V>(ops, block.clone(), i, j, mask) };
            i += R;
        }
        while i < ops.m {
            // SAFETY: the row lies in C.
            unsafe { tile::<1, V>(ops, block.clone(), i, j, mask) };
            i += 1;
        }
    }

    /// C[i..i+R, j..] over one block of K: the block's sums from zero, into C.
    #[inline(always)]
    unsafe fn tile<const R: usize, const V: usize>(
        ops: &Operands,
        block: std::ops::Range<usize>,
        i: usize,
        j: usize,
        mask: __mmask16,
    ) {
        // SAFETY (the whole body): row k of B holds the band's columns, the masked
        // vector's lanes past C's width are neither read nor written, and (i + r, k)
        // lies in A.
        unsafe {
            let mut sums = [[_mm512_setzero_ps(); V]; R];
            for k in block.clone() {
                let row = ops.b.offset(k as isize * ops.rsb).add(j);
                let mut b = [_mm512_setzero_ps(); V];
                for (v, b) in b.iter_mut().enumerate() {
                    *b = if v + 1 < V {
                        _mm512_loadu_ps(row.add(16 * v))
                    } else {
                        _mm512_maskz_loadu_ps(mask, row.add(16 * v))
                    };
                }
                for (r, sums) in sums.iter_mut().enumerate() {
                    let a = _mm512_set1_ps(*ops.a.offset((i + r) as isize * ops.rsa + k as isize * ops.csa));
                    for (sum, &b) in sums.iter_mut().zip(&b) {
                        *sum = _mm512_fmadd_ps(a, b, *sum);
                    }
                }
            }
            let overwrite = block.start == 0 && ops.beta_zero;
            for (r, sums) in sums.iter().enumerate() {
                let row = ops.c.offset((i + r) as isize * ops.rsc).add(j);
                for (v, &sum) in sums.iter().enumerate() {
                    let lanes = if v + 1 < V { !0 } else { mask };
                    let out = row.add(16 * v);
                    let value = if overwrite { sum } else { _mm512_add_ps(_mm512_maskz_loadu_ps(lanes, out), sum) };
                    _mm512_mask_storeu_ps(out, lanes, value);
                }
            }
        }
    }
}

//! The instruction's kernel: `VDPBF16PS` tiles, and the packing's conversions by
//! `VCVTNE2PS2BF16`.

use std::arch::x86_64::*;

use super::{INSTRUCTION_TILE, LANES, Packed};

/// # Safety
/// The CPU has AVX-512F and AVX512-BF16, and `packed` passed [`Packed::check`] for `dst`.
#[target_feature(enable = "avx512f,avx512bf16")]
pub(super) unsafe fn product(dst: &mut [f32], packed: &Packed<'_>) {
    tiles!(packed, INSTRUCTION_TILE, |row, col, rows, vectors| {
        // SAFETY: as this function's; the tile lies inside the product.
        unsafe { dispatch!(tile, rows, vectors, dst, packed, row, col) }
    });
}

/// [`super::convert`] by `VCVTNE2PS2BF16`, 32 values at a time.
///
/// # Safety
/// The CPU has AVX-512F, -BW and -BF16.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
pub(super) unsafe fn convert(src: &[f32], out: &mut [u16]) {
    let n = src.len().min(out.len());
    let whole = n / 32 * 32;
    for i in (0..whole).step_by(32) {
        // SAFETY: i + 32 ≤ n, inside both slices.
        unsafe {
            let lo = _mm512_loadu_ps(src.as_ptr().add(i));
            let hi = _mm512_loadu_ps(src.as_ptr().add(i + 16));
            let bf: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(hi, lo));
            _mm512_storeu_si512(out.as_mut_ptr().add(i).cast(), bf);
        }
    }
    for i in whole..n {
        out[i] = super::to_bf16(src[i]);
    }
}

/// [`super::interleave`] by `VCVTNE2PS2BF16` and a shuffle of the halves, 16 words at a time.
///
/// # Safety
/// As [`convert`]'s.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
pub(super) unsafe fn interleave(even: &[f32], odd: Option<&[f32]>, out: &mut [u32]) {
    let n = out.len().min(even.len());
    let whole = n / 16 * 16;
    // Output halves 2i and 2i + 1 are even[i] (element i of the conversion) and odd[i]
    // (element 16 + i).
    let order: [i16; 32] = std::array::from_fn(|h| (h / 2 + 16 * (h % 2)) as i16);
    // SAFETY: `order` holds 64 bytes.
    let order = unsafe { _mm512_loadu_si512(order.as_ptr().cast()) };
    for i in (0..whole).step_by(16) {
        // SAFETY: i + 16 ≤ n, inside every slice (`odd` is as long as `even`).
        unsafe {
            let e = _mm512_loadu_ps(even.as_ptr().add(i));
            let o = match odd {
                Some(odd) => _mm512_loadu_ps(odd[..n].as_ptr().add(i)),
                None => _mm512_setzero_ps(),
            };
            let bf: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(o, e));
            _mm512_storeu_si512(out.as_mut_ptr().add(i).cast(), _mm512_permutexvar_epi16(order, bf));
        }
    }
    for i in whole..n {
        let o = odd.map_or(0, |odd| super::to_bf16(odd[i]));
        out[i] = u32::from(super::to_bf16(even[i])) | (u32::from(o) << 16);
    }
}

/// One `VDPBF16PS` on 16 lanes: `src` plus the products of the pairs `a` and `b`.
///
/// # Safety
/// The CPU has AVX-512F and AVX512-BF16.
#[target_feature(enable = "avx512f,avx512bf16")]
pub(super) unsafe fn lanes(src: &[f32; 16], a: &[u32; 16], b: &[u32; 16]) -> [f32; 16] {
    let mut out = [0.0f32; 16];
    // SAFETY: each array holds 16 elements of 4 bytes, one vector.
    unsafe {
        let r = _mm512_dpbf16_ps(
            _mm512_loadu_ps(src.as_ptr()),
            bh(_mm512_loadu_si512(a.as_ptr().cast())),
            bh(_mm512_loadu_si512(b.as_ptr().cast())),
        );
        _mm512_storeu_ps(out.as_mut_ptr(), r);
    }
    out
}

/// A vector of 32 bf16 (as the instruction reads it) from its bits.
#[inline(always)]
fn bh(bits: __m512i) -> __m512bh {
    // SAFETY: both are 512 bits of plain data.
    unsafe { std::mem::transmute(bits) }
}

/// The lanes of vector `v` of a tile whose columns are `cols`, as a store mask.
#[inline(always)]
fn mask(cols: usize, v: usize) -> __mmask16 {
    let valid = cols.saturating_sub(v * LANES).min(LANES);
    ((1u32 << valid) - 1) as __mmask16
}

/// One tile: rows `[row, row + R)`, columns `[col, col + 16·V)` (cut at the product's edge).
///
/// # Safety
/// As [`product`]'s, and the tile's first row and column lie inside the product.
#[target_feature(enable = "avx512f,avx512bf16")]
#[inline]
unsafe fn tile<const R: usize, const V: usize>(dst: &mut [f32], p: &Packed<'_>, row: usize, col: usize) {
    let cols = (p.cols - col).min(V * LANES);
    let mut acc = [[_mm512_setzero_ps(); V]; R];
    let out = dst.as_mut_ptr();
    if p.accumulate {
        for (r, acc) in acc.iter_mut().enumerate() {
            for (v, acc) in acc.iter_mut().enumerate() {
                // SAFETY: the masked lanes are the tile's columns of row `row + r`, inside `dst`.
                *acc = unsafe {
                    _mm512_maskz_loadu_ps(mask(cols, v), out.add((row + r) * p.cols + col + v * LANES))
                };
            }
        }
    }
    let (left, right) = (p.left.as_ptr(), p.right.as_ptr());
    for pair in 0..p.pairs {
        // SAFETY: `check` proved `right` holds `pairs × stride` words, the stride a whole
        // number of vectors covering every column; `left` holds `rows × pairs`.
        unsafe {
            let mut b = [_mm512_setzero_si512(); V];
            for (v, b) in b.iter_mut().enumerate() {
                *b = _mm512_loadu_si512(right.add(pair * p.stride + col + v * LANES).cast::<__m512i>());
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = _mm512_set1_epi32(*left.add(p.left_at(row + r, pair)) as i32);
                for (acc, b) in acc.iter_mut().zip(&b) {
                    *acc = _mm512_dpbf16_ps(*acc, bh(a), bh(*b));
                }
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        for (v, acc) in acc.iter().enumerate() {
            // SAFETY: as the loads'.
            unsafe {
                _mm512_mask_storeu_ps(out.add((row + r) * p.cols + col + v * LANES), mask(cols, v), *acc)
            };
        }
    }
}

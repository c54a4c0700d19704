//! The emulation: the instruction's lane in f32 arithmetic (`dot_pair`), tile by tile.

use super::{LANES, Packed, flush, halves};

/// Tiles (rows, vectors) for AVX-512's 32 registers and for AVX2's 16 (a 16-column vector
/// is two of them there).
const AVX512_TILE: (usize, usize) = (6, 2);
const AVX2_TILE: (usize, usize) = (3, 1);

/// Nonzero accumulators below this need the flushing kernel ([`Packed::flushes`]).
const SMALLEST_START: f32 = 7.888_609e-31; // 2⁻¹⁰⁰

pub(super) fn product(dst: &mut [f32], packed: &Packed<'_>) {
    let flushes =
        packed.flushes || (packed.accumulate && dst.iter().any(|v| *v != 0.0 && v.abs() < SMALLEST_START));
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, the feature `product_avx512` is compiled for.
            unsafe { product_avx512(dst, packed, flushes) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA, the features `product_avx2` is compiled for.
            unsafe { product_avx2(dst, packed, flushes) };
            return;
        }
    }
    product_any(dst, packed, flushes, AVX2_TILE);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn product_avx512(dst: &mut [f32], packed: &Packed<'_>, flushes: bool) {
    use x86::plain_avx512;
    if flushes {
        product_any(dst, packed, true, AVX512_TILE);
    } else {
        tiles!(packed, AVX512_TILE, |row, col, rows, vectors| {
            // SAFETY: the CPU has AVX-512F; the tile lies inside the product, whose operands
            // `Packed::check` proved.
            unsafe { dispatch!(plain_avx512, rows, vectors, dst, packed, row, col) };
        });
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn product_avx2(dst: &mut [f32], packed: &Packed<'_>, flushes: bool) {
    use x86::plain_avx2;
    if flushes {
        product_any(dst, packed, true, AVX2_TILE);
    } else {
        tiles!(packed, AVX2_TILE, |row, col, rows, vectors| {
            // SAFETY: the CPU has AVX2 and FMA; as above.
            unsafe { dispatch!(plain_avx2, rows, vectors, dst, packed, row, col) };
        });
    }
}

/// Every width of the emulation this CPU can run, on one product: `(name, bits)`.
#[cfg(test)]
pub(super) fn every_width(dst: &[f32], packed: &Packed<'_>) -> Vec<(&'static str, Vec<u32>)> {
    let mut all = Vec::new();
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for flushes in [false, true] {
        let mut d = dst.to_vec();
        product_any(&mut d, packed, flushes, AVX2_TILE);
        all.push((if flushes { "any, flushing" } else { "any" }, bits(&d)));
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                let mut d = dst.to_vec();
                // SAFETY: the CPU has AVX-512F.
                unsafe { product_avx512(&mut d, packed, flushes) };
                all.push((if flushes { "AVX-512, flushing" } else { "AVX-512" }, bits(&d)));
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                let mut d = dst.to_vec();
                // SAFETY: the CPU has AVX2 and FMA.
                unsafe { product_avx2(&mut d, packed, flushes) };
                all.push((if flushes { "AVX2, flushing" } else { "AVX2" }, bits(&d)));
            }
        }
    }
    all
}

/// The plain tile (no flushes) written out in vector instructions: the same operations in
/// the same order as [`tile`]'s, so the same bits.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{LANES, Packed};

    const HIGH: i32 = 0xffff_0000_u32 as i32;

    /// # Safety
    /// The CPU has AVX-512F, the operands passed [`Packed::check`], the tile starts inside
    /// the product and `V` vectors cover its columns from `col`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(super) unsafe fn plain_avx512<const R: usize, const V: usize>(
        dst: &mut [f32],
        p: &Packed<'_>,
        row: usize,
        col: usize,
    ) {
        let cols = (p.cols - col).min(V * LANES);
        let mask = |v: usize| ((1u32 << cols.saturating_sub(v * LANES).min(LANES)) - 1) as __mmask16;
        let out = dst.as_mut_ptr();
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        if p.accumulate {
            for (r, acc) in acc.iter_mut().enumerate() {
                for (v, acc) in acc.iter_mut().enumerate() {
                    // SAFETY: the masked lanes are the tile's columns of row `row + r`.
                    *acc = unsafe {
                        _mm512_maskz_loadu_ps(mask(v), out.add((row + r) * p.cols + col + v * LANES))
                    };
                }
            }
        }
        let (left, right, high) = (p.left.as_ptr(), p.right.as_ptr(), _mm512_set1_epi32(HIGH));
        for pair in 0..p.pairs {
            let (mut even, mut odd) = ([_mm512_setzero_ps(); V], [_mm512_setzero_ps(); V]);
            for v in 0..V {
                // SAFETY: `right` holds `pairs × stride` words, the stride covering every
                // vector of the tile.
                let w = unsafe { _mm512_loadu_si512(right.add(pair * p.stride + col + v * LANES).cast()) };
                even[v] = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(w));
                odd[v] = _mm512_castsi512_ps(_mm512_and_si512(w, high));
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                // SAFETY: `left` holds `rows × pairs` words.
                let word = unsafe { *left.add(p.left_at(row + r, pair)) };
                let a0 = _mm512_set1_ps(f32::from_bits(word << 16));
                let a1 = _mm512_set1_ps(f32::from_bits(word & 0xffff_0000));
                for v in 0..V {
                    acc[v] = _mm512_fmadd_ps(a0, even[v], _mm512_fmadd_ps(a1, odd[v], acc[v]));
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            for (v, acc) in acc.iter().enumerate() {
                // SAFETY: as the loads'.
                unsafe {
                    _mm512_mask_storeu_ps(out.add((row + r) * p.cols + col + v * LANES), mask(v), *acc)
                };
            }
        }
    }

    /// # Safety
    /// As [`plain_avx512`]'s, with AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn plain_avx2<const R: usize, const V: usize>(
        dst: &mut [f32],
        p: &Packed<'_>,
        row: usize,
        col: usize,
    ) {
        // A 16-column vector is two AVX2 registers; the tile's edge goes through a buffer.
        let cols = (p.cols - col).min(V * LANES);
        let mut acc = [[[_mm256_setzero_ps(); 2]; V]; R];
        let mut edge = [0.0f32; 4 * LANES];
        if p.accumulate {
            for (r, acc) in acc.iter_mut().enumerate() {
                edge[..cols].copy_from_slice(&dst[(row + r) * p.cols + col..][..cols]);
                for (v, acc) in acc.iter_mut().enumerate() {
                    for (h, acc) in acc.iter_mut().enumerate() {
                        // SAFETY: `edge` holds 64 f32, beyond any V · 16.
                        *acc = unsafe { _mm256_loadu_ps(edge.as_ptr().add(v * LANES + 8 * h)) };
                    }
                }
            }
        }
        let (left, right, high) = (p.left.as_ptr(), p.right.as_ptr(), _mm256_set1_epi32(HIGH));
        for pair in 0..p.pairs {
            let (mut even, mut odd) = ([[_mm256_setzero_ps(); 2]; V], [[_mm256_setzero_ps(); 2]; V]);
            for v in 0..V {
                for h in 0..2 {
                    // SAFETY: as in `plain_avx512`.
                    let w = unsafe {
                        _mm256_loadu_si256(right.add(pair * p.stride + col + v * LANES + 8 * h).cast())
                    };
                    even[v][h] = _mm256_castsi256_ps(_mm256_slli_epi32::<16>(w));
                    odd[v][h] = _mm256_castsi256_ps(_mm256_and_si256(w, high));
                }
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                // SAFETY: as in `plain_avx512`.
                let word = unsafe { *left.add(p.left_at(row + r, pair)) };
                let a0 = _mm256_set1_ps(f32::from_bits(word << 16));
                let a1 = _mm256_set1_ps(f32::from_bits(word & 0xffff_0000));
                for v in 0..V {
                    for h in 0..2 {
                        acc[v][h] =
                            _mm256_fmadd_ps(a0, even[v][h], _mm256_fmadd_ps(a1, odd[v][h], acc[v][h]));
                    }
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            for (v, acc) in acc.iter().enumerate() {
                for (h, acc) in acc.iter().enumerate() {
                    // SAFETY: as the loads'.
                    unsafe { _mm256_storeu_ps(edge.as_mut_ptr().add(v * LANES + 8 * h), *acc) };
                }
            }
            dst[(row + r) * p.cols + col..][..cols].copy_from_slice(&edge[..cols]);
        }
    }
}

/// The same arithmetic whatever the vector width (`mul_add` is fused either way).
#[inline(always)]
fn product_any(dst: &mut [f32], packed: &Packed<'_>, flushes: bool, shape: (usize, usize)) {
    tiles!(packed, shape, |row, col, rows, vectors| {
        if flushes {
            dispatch!(flushing, rows, vectors, dst, packed, row, col);
        } else {
            dispatch!(plain, rows, vectors, dst, packed, row, col);
        }
    });
}

/// A tile whose every step is flushed as the instruction flushes it.
#[inline(always)]
fn flushing<const R: usize, const V: usize>(dst: &mut [f32], p: &Packed<'_>, row: usize, col: usize) {
    tile::<R, V, true>(dst, p, row, col);
}

/// A tile of operands that cannot make a subnormal ([`Packed::flushes`]): the flushes left
/// out change no bit.
#[inline(always)]
fn plain<const R: usize, const V: usize>(dst: &mut [f32], p: &Packed<'_>, row: usize, col: usize) {
    tile::<R, V, false>(dst, p, row, col);
}

/// A word's two values, flushed when `FLUSH`.
#[inline(always)]
fn split<const FLUSH: bool>(word: u32) -> (f32, f32) {
    if FLUSH { halves(word) } else { (f32::from_bits(word << 16), f32::from_bits(word & 0xffff_0000)) }
}

/// A step's result, flushed when `FLUSH`.
#[inline(always)]
fn step<const FLUSH: bool>(v: f32) -> f32 {
    if FLUSH { flush(v) } else { v }
}

#[inline(always)]
fn tile<const R: usize, const V: usize, const FLUSH: bool>(
    dst: &mut [f32],
    p: &Packed<'_>,
    row: usize,
    col: usize,
) {
    let cols = (p.cols - col).min(V * LANES);
    let mut acc = [[[0.0f32; LANES]; V]; R];
    if p.accumulate {
        for (r, acc) in acc.iter_mut().enumerate() {
            let out = &dst[(row + r) * p.cols + col..][..cols];
            for (c, v) in out.iter().enumerate() {
                acc[c / LANES][c % LANES] = flush(*v);
            }
        }
    }
    for pair in 0..p.pairs {
        let right = &p.right[pair * p.stride + col..][..V * LANES];
        let mut even = [[0.0f32; LANES]; V];
        let mut odd = [[0.0f32; LANES]; V];
        for v in 0..V {
            for l in 0..LANES {
                (even[v][l], odd[v][l]) = split::<FLUSH>(right[v * LANES + l]);
            }
        }
        for (r, acc) in acc.iter_mut().enumerate() {
            let (a0, a1) = split::<FLUSH>(p.left[p.left_at(row + r, pair)]);
            for v in 0..V {
                for l in 0..LANES {
                    let t = step::<FLUSH>(a1.mul_add(odd[v][l], acc[v][l]));
                    acc[v][l] = step::<FLUSH>(a0.mul_add(even[v][l], t));
                }
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        let out = &mut dst[(row + r) * p.cols + col..][..cols];
        for (c, v) in out.iter_mut().enumerate() {
            *v = acc[c / LANES][c % LANES];
        }
    }
}

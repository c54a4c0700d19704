//! The operands packed as the kernels read them: rounded to bf16, in pairs along the inner
//! dimension, the right operand's columns padded to whole vectors.

use super::super::View;
use super::{Bf16Kernel, LANES, to_bf16};

/// A bf16 value's magnitude bits less one (wrapping, so a zero's is the largest): a value is
/// nonzero and below 2⁻⁵⁰ in magnitude, an operand the emulation's flush-free kernel cannot take
/// ([`Packed::flushes`] says why), when this is below [`TINY`]. The packing keeps the least of
/// them, a vector minimum, rather than or-ing flags, whose chain of mask operations was the
/// packing's bottleneck.
#[inline(always)]
fn magnitude_less_one(h: u16) -> u16 {
    (h & 0x7fff).wrapping_sub(1)
}

/// [`magnitude_less_one`] of the smallest magnitude that is not tiny: 2⁻⁵⁰ (exponent 77).
const TINY: u16 = (77 << 7) - 1;

/// `src` rounded to bf16 into `out` (as long); returns whether any is tiny. With `hardware`
/// (the instruction's kernel, which needs no such answer: false), by `VCVTNE2PS2BF16`.
#[inline(always)]
fn convert(hardware: bool, src: &[f32], out: &mut [u16]) -> bool {
    #[cfg(target_arch = "x86_64")]
    if hardware {
        // SAFETY: the instruction's kernel runs only where the CPU has AVX512-BF16 and -BW.
        unsafe { super::instruction::convert(src, out) };
        return false;
    }
    let _ = hardware;
    let mut least = u16::MAX;
    for (o, x) in out.iter_mut().zip(src) {
        *o = to_bf16(*x);
        least = least.min(magnitude_less_one(*o));
    }
    least < TINY
}

/// The words of two rows, `even[j]` in the low half and `odd[j]` (0 without it) in the high;
/// returns whether any value is tiny (with `hardware`, as [`convert`]).
#[inline(always)]
fn interleave(hardware: bool, even: &[f32], odd: Option<&[f32]>, out: &mut [u32]) -> bool {
    #[cfg(target_arch = "x86_64")]
    if hardware {
        // SAFETY: as in `convert`.
        unsafe { super::instruction::interleave(even, odd, out) };
        return false;
    }
    let _ = hardware;
    let mut least = u16::MAX;
    match odd {
        Some(odd) => {
            for ((w, e), o) in out.iter_mut().zip(even).zip(odd) {
                let (e, o) = (to_bf16(*e), to_bf16(*o));
                least = least.min(magnitude_less_one(e)).min(magnitude_less_one(o));
                *w = u32::from(e) | (u32::from(o) << 16);
            }
        }
        None => {
            for (w, e) in out.iter_mut().zip(even) {
                let e = to_bf16(*e);
                least = least.min(magnitude_less_one(e));
                *w = u32::from(e);
            }
        }
    }
    least < TINY
}

/// The first `len` words of `out`, which grows to hold them and never shrinks: the words it had
/// keep their values (only new ones are zeroed), so the caller writes every word it will read.
/// (Zeroing them for every product took a twentieth of a bf16 step.)
fn words(out: &mut Vec<u32>, len: usize) -> &mut [u32] {
    if out.len() < len {
        out.resize(len, 0);
    }
    &mut out[..len]
}

/// Whether a bf16 value is tiny (see [`magnitude_less_one`]).
#[inline(always)]
fn tiny(h: u16) -> bool {
    magnitude_less_one(h) < TINY
}

/// `dst[c * dst_stride + r] = src[r * cols + c]` for the `rows × cols` words of `src`: in
/// 16 × 16 blocks in AVX-512 registers where the CPU has it, the edges (and every block
/// elsewhere) one word at a time in blocks that stay in cache.
pub(super) fn transpose(src: &[u32], rows: usize, cols: usize, dst: &mut [u32], dst_stride: usize) {
    const BLOCK: usize = 16;
    assert!(src.len() >= rows * cols, "invariant: the source holds rows × cols words");
    assert!(
        cols == 0 || rows == 0 || dst.len() >= (cols - 1) * dst_stride + rows,
        "invariant: the destination fits"
    );
    let mut done = (0, 0);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") && dst_stride >= rows {
        let (full_rows, full_cols) = (rows / BLOCK * BLOCK, cols / BLOCK * BLOCK);
        for r0 in (0..full_rows).step_by(BLOCK) {
            for c0 in (0..full_cols).step_by(BLOCK) {
                // SAFETY: the CPU has AVX-512F; the block's 16 rows of 16 words lie inside `src`
                // (r0 + 16 ≤ rows, c0 + 16 ≤ cols) and its 16 columns inside `dst` (the asserts).
                unsafe { transpose_block(src, cols, r0, c0, dst, dst_stride) };
            }
        }
        done = (full_rows, full_cols);
    }
    // What the blocks left: the last rows across every column, and the last columns of the rows
    // the blocks covered.
    for r in done.0..rows {
        for c in 0..cols {
            dst[c * dst_stride + r] = src[r * cols + c];
        }
    }
    for r in 0..done.0 {
        for c in done.1..cols {
            dst[c * dst_stride + r] = src[r * cols + c];
        }
    }
}

/// One 16 × 16 block of [`transpose`], rows `r0..r0 + 16` and columns `c0..c0 + 16` of `src`.
///
/// # Safety
/// The CPU has AVX-512F, and the block lies inside both slices.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn transpose_block(
    src: &[u32],
    cols: usize,
    r0: usize,
    c0: usize,
    dst: &mut [u32],
    dst_stride: usize,
) {
    use std::arch::x86_64::*;
    let mut r = [_mm512_setzero_si512(); 16];
    for (i, r) in r.iter_mut().enumerate() {
        // SAFETY: the caller's.
        *r = unsafe { _mm512_loadu_si512(src.as_ptr().add((r0 + i) * cols + c0).cast()) };
    }
    // Within each 128-bit lane: pairs of rows interleaved, then 4 × 4 blocks transposed; u[4g + j]
    // lane L is then column 4L + j of rows 4g..4g + 4.
    let mut t = [_mm512_setzero_si512(); 16];
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_epi32(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_epi32(r[2 * i], r[2 * i + 1]);
    }
    let mut u = [_mm512_setzero_si512(); 16];
    for g in 0..4 {
        u[4 * g] = _mm512_unpacklo_epi64(t[4 * g], t[4 * g + 2]);
        u[4 * g + 1] = _mm512_unpackhi_epi64(t[4 * g], t[4 * g + 2]);
        u[4 * g + 2] = _mm512_unpacklo_epi64(t[4 * g + 1], t[4 * g + 3]);
        u[4 * g + 3] = _mm512_unpackhi_epi64(t[4 * g + 1], t[4 * g + 3]);
    }
    // Column 4L + j is lane L of u[j], u[4 + j], u[8 + j], u[12 + j], in that order.
    for j in 0..4 {
        let p_lo = _mm512_shuffle_i32x4::<0x44>(u[j], u[4 + j]);
        let p_hi = _mm512_shuffle_i32x4::<0xee>(u[j], u[4 + j]);
        let q_lo = _mm512_shuffle_i32x4::<0x44>(u[8 + j], u[12 + j]);
        let q_hi = _mm512_shuffle_i32x4::<0xee>(u[8 + j], u[12 + j]);
        let columns = [
            _mm512_shuffle_i32x4::<0x88>(p_lo, q_lo),
            _mm512_shuffle_i32x4::<0xdd>(p_lo, q_lo),
            _mm512_shuffle_i32x4::<0x88>(p_hi, q_hi),
            _mm512_shuffle_i32x4::<0xdd>(p_hi, q_hi),
        ];
        for (lane, column) in columns.iter().enumerate() {
            let c = 4 * lane + j;
            // SAFETY: the caller's.
            unsafe { _mm512_storeu_si512(dst.as_mut_ptr().add((c0 + c) * dst_stride + r0).cast(), *column) };
        }
    }
}

/// The words of `out` as bf16 values, the even element of each first (little-endian halves).
fn halves_of(out: &mut [u32]) -> &mut [u16] {
    // SAFETY: u16 has no invalid bit patterns and a u32 slice is aligned for u16, so the view
    // covers the same bytes exactly (`align_to_mut` puts nothing in the prefix or suffix).
    let (prefix, halves, suffix) = unsafe { out.align_to_mut::<u16>() };
    debug_assert!(prefix.is_empty() && suffix.is_empty());
    halves
}

thread_local! {
    /// Each thread's words before a transposition.
    static STAGING: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Defines `$name`, whose `$body` is compiled for AVX-512F, for AVX2 and for any CPU, and runs
/// the widest this one has: the packing loops then convert a vector of values at a time. (A
/// closure in the body is compiled for any CPU: the hot loops keep out of closures.)
macro_rules! widest {
    ($(#[$meta:meta])* $name:ident($($arg:ident: $ty:ty),*) -> $ret:ty $body:block) => {
        $(#[$meta])*
        pub(crate) fn $name($($arg: $ty),*) -> $ret {
            #[inline(always)]
            fn any($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) -> $ret { any($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                fn avx2($($arg: $ty),*) -> $ret { any($($arg),*) }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F.
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU has AVX2 and FMA.
                    return unsafe { avx2($($arg),*) };
                }
            }
            any($($arg),*)
        }
    };
}

widest! {
/// The left operand as the kernels read it, row i's pair p at `i * steps.0 + p * steps.1`
/// (rows of pairs, or pairs of rows for a transposed operand); returns the pairs a row, the
/// steps, and whether any value is [`tiny`].
pack_left(a: View<'_>, out: &mut Vec<u32>, kernel: Bf16Kernel) -> (usize, (usize, usize), bool) {
    let hardware = kernel == Bf16Kernel::Instruction;
    let (m, k) = (a.rows, a.cols);
    let pairs = k.div_ceil(2);
    let out = words(out, m * pairs);
    if m == 0 || k == 0 {
        return (pairs, (pairs, 1), false);
    }
    a.check();
    let mut any = false;
    let mut steps = (pairs, 1);
    if a.col_stride == 1 {
        for (i, row) in out.chunks_exact_mut(pairs).enumerate() {
            any |= convert(hardware, &a.data[i * a.row_stride..][..k], &mut halves_of(row)[..k]);
            // An odd k: the last word's high half is 0.
            if k % 2 == 1 {
                row[pairs - 1] &= 0xffff;
            }
        }
    } else if a.row_stride == 1 {
        // A transposed operand: pair p of every row comes from source rows 2p and 2p + 1,
        // interleaved into `pairs × m` words that the kernels read as they are.
        for (p, words) in out.chunks_exact_mut(m).enumerate() {
            let even = &a.data[2 * p * a.col_stride..][..m];
            let odd = if 2 * p + 1 < k { Some(&a.data[(2 * p + 1) * a.col_stride..][..m]) } else { None };
            any |= interleave(hardware, even, odd, words);
        }
        steps = (1, m);
    } else {
        for i in 0..m {
            for p in 0..pairs {
                let at = |q: usize| if q < k { a.data[i * a.row_stride + q * a.col_stride] } else { 0.0 };
                let (e, o) = (to_bf16(at(2 * p)), to_bf16(at(2 * p + 1)));
                any |= tiny(e) | tiny(o);
                out[i * pairs + p] = u32::from(e) | (u32::from(o) << 16);
            }
        }
    }
    (pairs, steps, any)
}
}

widest! {
/// The right operand as the kernels read it, pair p of column j at `[p * stride + j]`, the
/// columns padded with zeros to a whole number of vectors; returns `(pairs, stride)` and
/// whether any value is [`tiny`].
pack_right(b: View<'_>, out: &mut Vec<u32>, kernel: Bf16Kernel) -> ((usize, usize), bool) {
    let hardware = kernel == Bf16Kernel::Instruction;
    let (k, n) = (b.rows, b.cols);
    let (pairs, stride) = (k.div_ceil(2), n.div_ceil(LANES) * LANES);
    let out = words(out, pairs * stride);
    if k == 0 || n == 0 {
        return ((pairs, stride), false);
    }
    // The padding columns are 0; every other word is written below.
    if stride > n {
        out.chunks_exact_mut(stride).for_each(|row| row[n..].fill(0));
    }
    b.check();
    let mut any = false;
    if b.col_stride == 1 {
        for (p, row) in out.chunks_exact_mut(stride).enumerate() {
            let even = &b.data[2 * p * b.row_stride..][..n];
            let odd = if 2 * p + 1 < k { Some(&b.data[(2 * p + 1) * b.row_stride..][..n]) } else { None };
            any |= interleave(hardware, even, odd, &mut row[..n]);
        }
    } else if b.row_stride == 1 {
        // A transposed operand: column j's pairs are adjacent in source row j; converted into
        // `n × pairs` words, then transposed.
        let mut staging = STAGING.with_borrow_mut(std::mem::take);
        let staged = words(&mut staging, n * pairs);
        for (j, row) in staged.chunks_exact_mut(pairs).enumerate() {
            any |= convert(hardware, &b.data[j * b.col_stride..][..k], &mut halves_of(row)[..k]);
            if k % 2 == 1 {
                row[pairs - 1] &= 0xffff;
            }
        }
        transpose(staged, n, pairs, out, stride);
        STAGING.with_borrow_mut(|kept| *kept = staging);
    } else {
        for p in 0..pairs {
            for j in 0..n {
                let at = |q: usize| if q < k { b.data[q * b.row_stride + j * b.col_stride] } else { 0.0 };
                let (e, o) = (to_bf16(at(2 * p)), to_bf16(at(2 * p + 1)));
                any |= tiny(e) | tiny(o);
                out[p * stride + j] = u32::from(e) | (u32::from(o) << 16);
            }
        }
    }
    ((pairs, stride), any)
}
}

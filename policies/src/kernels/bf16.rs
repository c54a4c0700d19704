//! bf16 products with f32 accumulation, in one order on every CPU: with the AVX512-BF16
//! instruction `VDPBF16PS` where the CPU has it, and emulated exactly, bit for bit, elsewhere.
//!
//! **The arithmetic.** Both operands are rounded to bf16 as `VCVTNE2PS2BF16` rounds them
//! ([`to_bf16`]: to nearest, ties to even; a subnormal input becomes a zero of its sign; a NaN
//! stays a quiet NaN). The inner dimension is read in pairs (2p, 2p + 1), the last one padded
//! with zeros when it is odd; every element of the result is one chain over the pairs in order,
//! starting from 0 (or from the destination's value when accumulating), each pair's step being
//! one lane of `VDPBF16PS` ([`dot_pair`]): `t = round(acc + a₂ₚ₊₁·b₂ₚ₊₁)`, then
//! `acc = round(t + a₂ₚ·b₂ₚ)`, each product exact, each sum rounded to f32 (to nearest, ties to
//! even), and any subnormal input, `t` or result read or written as a zero of its sign. That is
//! what the instruction computes: the hardware's own outputs, 65,536 lanes of it recorded on an
//! AMD EPYC (Zen 5), are the tests' vectors (`tests/data/avx512-bf16/`).
//!
//! **Two kernels, one result.** The element's chain does not depend on how the product is cut
//! into tiles, so the instruction's kernel (tiles of [`INSTRUCTION_TILE`]) and the emulation
//! (f32 fused multiply-adds on the bf16 values, which give each step's single rounding exactly,
//! with the flushes done by hand) give the same bits; a test runs both on the same products.
//! [`kernel`] picks the instruction when the CPU has it, unless `FLEET_BF16=emulated` asks for
//! the emulation (to measure it, or to check the two agree on one machine).
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicU8, Ordering};

use super::View;

/// f32 lanes of a vector of the kernels: the width of a tile's column block.
const LANES: usize = 16;

/// Rows × 16-column vectors of a tile of the instruction's kernel: 24 accumulators, the 4
/// vectors of the right operand and a broadcast fit AVX-512's 32 registers.
const INSTRUCTION_TILE: (usize, usize) = (6, 4);

/// Which kernel computes the products of [`crate::Precision::Bf16`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bf16Kernel {
    /// `VDPBF16PS` (AVX512-BF16).
    Instruction,
    /// The same arithmetic in f32 fused multiply-adds, on any CPU.
    Emulated,
}

impl Bf16Kernel {
    /// The kernel's name as `summary.json` and the tools print it.
    pub fn name(self) -> &'static str {
        match self {
            Bf16Kernel::Instruction => "AVX512-BF16",
            Bf16Kernel::Emulated => "emulated",
        }
    }
}

/// Whether this CPU has `VDPBF16PS` (and AVX-512F, which it needs).
pub fn has_instruction() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        // Every CPU with AVX512-BF16 has AVX512-BW too, which the packing's shuffles use.
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The kernel this process computes bf16 products with: the instruction where the CPU has it,
/// the emulation elsewhere or when the environment sets `FLEET_BF16=emulated` (read once), or
/// what [`set_kernel`] chose.
pub fn kernel() -> Bf16Kernel {
    match CHOSEN.load(Ordering::Relaxed) {
        INSTRUCTION => Bf16Kernel::Instruction,
        EMULATED => Bf16Kernel::Emulated,
        _ => {
            let emulate = std::env::var("FLEET_BF16").is_ok_and(|v| v == "emulated");
            let chosen =
                if has_instruction() && !emulate { Bf16Kernel::Instruction } else { Bf16Kernel::Emulated };
            // A concurrent first call may have stored its own choice: both read the same
            // environment, so they agree.
            let _ = set_kernel(chosen);
            chosen
        }
    }
}

/// Makes `kernel` compute this process's bf16 products from now on (the bits are the same
/// either way: this is for measuring one against the other). The instruction is refused where
/// the CPU does not have it.
pub fn set_kernel(kernel: Bf16Kernel) -> Result<(), String> {
    if kernel == Bf16Kernel::Instruction && !has_instruction() {
        return Err("this CPU has no AVX512-BF16: its bf16 products are emulated".into());
    }
    CHOSEN.store(if kernel == Bf16Kernel::Instruction { INSTRUCTION } else { EMULATED }, Ordering::Relaxed);
    Ok(())
}

/// [`kernel`]'s choice: not made yet, or one of the two.
static CHOSEN: AtomicU8 = AtomicU8::new(0);
const INSTRUCTION: u8 = 1;
const EMULATED: u8 = 2;

/// `x` rounded to bf16 as `VCVTNE2PS2BF16` rounds it: to nearest, ties to even; a subnormal
/// becomes a zero of its sign; a NaN becomes the quiet NaN of its upper bits.
#[inline(always)]
pub fn to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    let magnitude = bits & 0x7fff_ffff;
    let rounded = if magnitude > 0x7f80_0000 {
        (bits >> 16) | 0x40
    } else if magnitude < 0x0080_0000 {
        (bits >> 16) & 0x8000
    } else {
        bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) >> 16
    };
    rounded as u16
}

/// `v`, or a zero of its sign when it is subnormal.
#[inline(always)]
fn flush(v: f32) -> f32 {
    if v.abs() < f32::MIN_POSITIVE { f32::from_bits(v.to_bits() & 0x8000_0000) } else { v }
}

/// A pair's two bf16 values as f32: (the even element, the low half; the odd one, the high
/// half), subnormals read as zero.
#[inline(always)]
fn halves(word: u32) -> (f32, f32) {
    (flush(f32::from_bits(word << 16)), flush(f32::from_bits(word & 0xffff_0000)))
}

/// One lane of `VDPBF16PS`: `acc` plus the products of the pairs `a` and `b` (words of two
/// bf16, the even element in the low half), the odd products first.
#[inline(always)]
pub fn dot_pair(acc: f32, a: u32, b: u32) -> f32 {
    let ((a0, a1), (b0, b1)) = (halves(a), halves(b));
    let t = flush(a1.mul_add(b1, flush(acc)));
    flush(a0.mul_add(b0, t))
}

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
        unsafe { instruction::convert(src, out) };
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
        unsafe { instruction::interleave(even, odd, out) };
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

/// Whether a bf16 value is tiny (see [`magnitude_less_one`]).
#[inline(always)]
fn tiny(h: u16) -> bool {
    magnitude_less_one(h) < TINY
}

/// `dst[c * dst_stride + r] = src[r * cols + c]` for the `rows × cols` words of `src`: in
/// 16 × 16 blocks in AVX-512 registers where the CPU has it, the edges (and every block
/// elsewhere) one word at a time in blocks that stay in cache.
fn transpose(src: &[u32], rows: usize, cols: usize, dst: &mut [u32], dst_stride: usize) {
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
    out.clear();
    out.resize(m * pairs, 0);
    if m == 0 || k == 0 {
        return (pairs, (pairs, 1), false);
    }
    a.check();
    let mut any = false;
    let mut steps = (pairs, 1);
    if a.col_stride == 1 {
        for (i, row) in out.chunks_exact_mut(pairs).enumerate() {
            // An odd k leaves the last word's high half 0.
            any |= convert(hardware, &a.data[i * a.row_stride..][..k], &mut halves_of(row)[..k]);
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
    out.clear();
    out.resize(pairs * stride, 0);
    if k == 0 || n == 0 {
        return ((pairs, stride), false);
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
        staging.clear();
        staging.resize(n * pairs, 0);
        for (j, words) in staging.chunks_exact_mut(pairs).enumerate() {
            any |= convert(hardware, &b.data[j * b.col_stride..][..k], &mut halves_of(words)[..k]);
        }
        transpose(&staging, n, pairs, out, stride);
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

/// A packed product: `dst` (row-major `rows × cols`) `=` (or `+=`) left · right.
#[derive(Clone, Copy)]
pub(crate) struct Packed<'a> {
    /// The left operand's words: row i's pair p at `i * left_steps.0 + p * left_steps.1`.
    pub left: &'a [u32],
    pub left_steps: (usize, usize),
    pub right: &'a [u32],
    pub rows: usize,
    pub cols: usize,
    pub pairs: usize,
    pub stride: usize,
    pub accumulate: bool,
    /// Whether an operand holds a nonzero value below 2⁻⁵⁰ in magnitude (as the packing
    /// found). Without one, and without a nonzero accumulator below 2⁻¹⁰⁰, every product is a
    /// multiple of 2⁻¹¹⁴ and every partial sum one of 2⁻¹²³, so none is subnormal and the
    /// emulation's flushes can be left out without changing a bit; with one, it flushes each
    /// step as the instruction does.
    pub flushes: bool,
}

impl Packed<'_> {
    /// Where row `i`'s pair `p` is in `left`.
    #[inline(always)]
    fn left_at(&self, i: usize, p: usize) -> usize {
        i * self.left_steps.0 + p * self.left_steps.1
    }

    /// Panics unless the slices hold what the shape says.
    fn check(&self, dst: &[f32]) {
        assert_eq!(dst.len(), self.rows * self.cols, "invariant: the destination is rows × cols");
        let last = (self.rows.max(1) - 1) * self.left_steps.0 + (self.pairs.max(1) - 1) * self.left_steps.1;
        assert!(self.pairs == 0 || self.left.len() > last, "invariant: the left operand is packed");
        assert!(
            self.stride >= self.cols.div_ceil(LANES) * LANES && self.right.len() >= self.pairs * self.stride,
            "invariant: the right operand is packed"
        );
    }
}

/// `dst = left · right` (or `+=`) with `kernel`.
pub(crate) fn product(kernel: Bf16Kernel, dst: &mut [f32], packed: &Packed<'_>) {
    packed.check(dst);
    if packed.rows == 0 || packed.cols == 0 {
        return;
    }
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Bf16Kernel::Instruction if has_instruction() => {
            // SAFETY: the CPU has AVX-512F and AVX512-BF16; `check` proved the operands'
            // lengths, which every access of the tiles stays within.
            unsafe { instruction::product(dst, packed) };
        }
        Bf16Kernel::Instruction => {
            panic!("invariant: the instruction's kernel runs only where the CPU has it")
        }
        Bf16Kernel::Emulated => emulated::product(dst, packed),
    }
}

/// Calls `$tile::<R, V>($dst, $packed, $row, $col)` for the run-time `rows` (1..=6) and
/// `vectors` (1..=4) of a tile.
macro_rules! dispatch {
    ($tile:ident, $rows:expr, $vectors:expr, $($arg:expr),*) => {
        match ($rows, $vectors) {
            (1, 1) => $tile::<1, 1>($($arg),*), (1, 2) => $tile::<1, 2>($($arg),*),
            (1, 3) => $tile::<1, 3>($($arg),*), (1, 4) => $tile::<1, 4>($($arg),*),
            (2, 1) => $tile::<2, 1>($($arg),*), (2, 2) => $tile::<2, 2>($($arg),*),
            (2, 3) => $tile::<2, 3>($($arg),*), (2, 4) => $tile::<2, 4>($($arg),*),
            (3, 1) => $tile::<3, 1>($($arg),*), (3, 2) => $tile::<3, 2>($($arg),*),
            (3, 3) => $tile::<3, 3>($($arg),*), (3, 4) => $tile::<3, 4>($($arg),*),
            (4, 1) => $tile::<4, 1>($($arg),*), (4, 2) => $tile::<4, 2>($($arg),*),
            (4, 3) => $tile::<4, 3>($($arg),*), (4, 4) => $tile::<4, 4>($($arg),*),
            (5, 1) => $tile::<5, 1>($($arg),*), (5, 2) => $tile::<5, 2>($($arg),*),
            (5, 3) => $tile::<5, 3>($($arg),*), (5, 4) => $tile::<5, 4>($($arg),*),
            (6, 1) => $tile::<6, 1>($($arg),*), (6, 2) => $tile::<6, 2>($($arg),*),
            (6, 3) => $tile::<6, 3>($($arg),*), (6, 4) => $tile::<6, 4>($($arg),*),
            _ => unreachable!("invariant: tiles have 1–6 rows and 1–4 vectors"),
        }
    };
}

/// Calls `$tile(dst, packed, row, col, rows, vectors)`-shaped code over the product in tiles
/// of `$shape` (rows, vectors): column blocks outside, so a block of the right operand stays
/// in cache while every row passes it. A macro rather than a function taking a closure: a
/// closure is compiled without its caller's target features, and its body would be scalar.
macro_rules! tiles {
    ($packed:expr, $shape:expr, |$row:ident, $col:ident, $rows:ident, $vectors:ident| $body:block) => {{
        let block = $shape.1 * LANES;
        let mut $col = 0;
        while $col < $packed.cols {
            let $vectors = ($packed.cols - $col).min(block).div_ceil(LANES);
            let mut $row = 0;
            while $row < $packed.rows {
                let $rows = ($packed.rows - $row).min($shape.0);
                $body
                $row += $rows;
            }
            $col += block;
        }
    }};
}

/// The emulation: the instruction's lane in f32 arithmetic ([`dot_pair`]).
mod emulated {
    use super::{LANES, Packed, flush, halves};

    /// Tiles (rows, vectors) for AVX-512's 32 registers and for AVX2's 16 (a 16-column vector
    /// is two of them there).
    const AVX512_TILE: (usize, usize) = (6, 2);
    const AVX2_TILE: (usize, usize) = (3, 1);

    /// Nonzero accumulators below this need the flushing kernel ([`Packed::flushes`]).
    const SMALLEST_START: f32 = 7.888_609e-31; // 2⁻¹⁰⁰

    pub(super) fn product(dst: &mut [f32], packed: &Packed<'_>) {
        let flushes = packed.flushes
            || (packed.accumulate && dst.iter().any(|v| *v != 0.0 && v.abs() < SMALLEST_START));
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
                    let w =
                        unsafe { _mm512_loadu_si512(right.add(pair * p.stride + col + v * LANES).cast()) };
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
}

/// The instruction's kernel.
#[cfg(target_arch = "x86_64")]
mod instruction {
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
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file of the recorded vectors.
    fn vectors(name: &str) -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/avx512-bf16").join(name);
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    fn u32s(bytes: &[u8]) -> Vec<u32> {
        bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    }

    fn u16s(bytes: &[u8]) -> Vec<u16> {
        bytes.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect()
    }

    /// Equal bits, or both NaN (the vectors do not pin NaN payloads of sums).
    fn same(got: f32, want: f32) -> bool {
        got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan())
    }

    /// One record of `dpbf16ps.bin`: the 16 lanes' accumulators, pair words of a and b, results.
    struct Lanes {
        src: Vec<f32>,
        a: Vec<u32>,
        b: Vec<u32>,
        result: Vec<f32>,
    }

    fn dot_records() -> Vec<Lanes> {
        let bytes = vectors("dpbf16ps.bin");
        assert_eq!(bytes.len(), 4096 * 256);
        bytes
            .chunks_exact(256)
            .map(|r| Lanes {
                src: u32s(&r[..64]).into_iter().map(f32::from_bits).collect(),
                a: u32s(&r[64..128]),
                b: u32s(&r[128..192]),
                result: u32s(&r[192..]).into_iter().map(f32::from_bits).collect(),
            })
            .collect()
    }

    #[test]
    fn the_conversion_is_the_instructions_on_every_recorded_input() {
        let bytes = vectors("cvtne2ps_pbh.bin");
        assert_eq!(bytes.len(), 4096 * 192);
        let (mut inputs, mut outputs) = (Vec::new(), Vec::new());
        for record in bytes.chunks_exact(192) {
            inputs.extend(u32s(&record[..128]).into_iter().map(f32::from_bits));
            outputs.extend(u16s(&record[128..]));
        }
        for (x, want) in inputs.iter().zip(&outputs) {
            assert_eq!(to_bf16(*x), *want, "{:#010x}", x.to_bits());
        }
        // The packing of both operands converts them the same way, contiguous and transposed:
        // element (i, q) of a left operand is half q % 2 of its row i's pair q / 2, of a right
        // one half i % 2 of column q's pair i / 2. The records hold values below 2⁻⁵⁰: the
        // packing says so.
        let (n, half) =
            (inputs.len(), |w: u32, q: usize| if q.is_multiple_of(2) { w as u16 } else { (w >> 16) as u16 });
        let mut packed = Vec::new();
        let mut kernels = vec![Bf16Kernel::Emulated];
        if has_instruction() {
            kernels.push(Bf16Kernel::Instruction);
        } else {
            eprintln!("this CPU has no AVX512-BF16: the instruction's conversion is not run");
        }
        for kernel in kernels {
            for (view, at) in [
                (View::new(&inputs, 1, n), &(|_: usize, q: usize| q) as &dyn Fn(usize, usize) -> usize),
                (View::new(&inputs, n / 32, 32).t(), &|i, q| q * 32 + i),
            ] {
                let (_, steps, tiny) = pack_left(view, &mut packed, kernel);
                assert!(tiny || kernel == Bf16Kernel::Instruction);
                for i in 0..view.rows {
                    for q in 0..view.cols {
                        let got = half(packed[i * steps.0 + (q / 2) * steps.1], q);
                        assert_eq!(got, outputs[at(i, q)], "left ({i}, {q})");
                    }
                }
            }
            for (view, at) in [
                (
                    View::new(&inputs, n / 32, 32),
                    &(|i: usize, q: usize| i * 32 + q) as &dyn Fn(usize, usize) -> usize,
                ),
                (View::new(&inputs, 32, n / 32).t(), &|i, q| q * (n / 32) + i),
            ] {
                let ((_, stride), tiny) = pack_right(view, &mut packed, kernel);
                assert!(tiny || kernel == Bf16Kernel::Instruction);
                for i in 0..view.rows {
                    for q in 0..view.cols {
                        assert_eq!(
                            half(packed[(i / 2) * stride + q], i),
                            outputs[at(i, q)],
                            "right ({i}, {q})"
                        );
                    }
                }
            }
        }
        let ordinary = [1.0f32, -3.5, 1e-10, 0.0, 1e-40, 6e4];
        assert!(
            !pack_left(View::new(&ordinary, 1, 6), &mut packed, Bf16Kernel::Emulated).2,
            "nothing below 2⁻⁵⁰ but a subnormal"
        );
        assert!(pack_right(View::new(&[1.0f32, 1e-20], 2, 1), &mut packed, Bf16Kernel::Emulated).1);
    }

    #[test]
    fn transposes_of_every_edge_move_every_word() {
        for (rows, cols, stride) in
            [(16, 16, 16), (37, 50, 40), (5, 3, 9), (128, 256, 128), (1, 17, 1), (33, 16, 48)]
        {
            let src: Vec<u32> = (0..rows * cols).map(|v| v as u32 * 7 + 1).collect();
            let mut dst = vec![0u32; (cols - 1) * stride + rows];
            transpose(&src, rows, cols, &mut dst, stride);
            for r in 0..rows {
                for c in 0..cols {
                    assert_eq!(dst[c * stride + r], src[r * cols + c], "{rows}×{cols} ({r}, {c})");
                }
            }
        }
    }

    #[test]
    fn every_recorded_lane_of_the_instruction_is_reproduced() {
        let records = dot_records();
        let mut lanes = 0;
        for (r, record) in records.iter().enumerate() {
            for i in 0..16 {
                let got = dot_pair(record.src[i], record.a[i], record.b[i]);
                assert!(
                    same(got, record.result[i]),
                    "record {r} lane {i}: {:#010x} + ({:#010x} · {:#010x}) gives {:#010x}, the instruction {:#010x}",
                    record.src[i].to_bits(),
                    record.a[i],
                    record.b[i],
                    got.to_bits(),
                    record.result[i].to_bits()
                );
                lanes += 1;
            }
        }
        assert_eq!(lanes, 65_536);
    }

    /// Every record through a kernel: a 16 × 16 product with one pair, row i of the left operand
    /// lane i's a, column j of the right one lane j's b, accumulated onto a destination whose
    /// diagonal holds the lanes' accumulators; element (i, i) is lane i.
    fn kernel_reproduces_the_lanes(kernel: Bf16Kernel) {
        for (r, record) in dot_records().iter().enumerate() {
            let mut dst = vec![0.0f32; 16 * 16];
            for i in 0..16 {
                dst[i * 16 + i] = record.src[i];
            }
            let packed = Packed {
                left: &record.a[..16],
                left_steps: (1, 1),
                right: &record.b[..16],
                rows: 16,
                cols: 16,
                pairs: 1,
                stride: 16,
                accumulate: true,
                flushes: true,
            };
            product(kernel, &mut dst, &packed);
            for i in 0..16 {
                assert!(
                    same(dst[i * 16 + i], record.result[i]),
                    "{kernel:?}, record {r} lane {i}: {:#010x}, the instruction {:#010x}",
                    dst[i * 16 + i].to_bits(),
                    record.result[i].to_bits()
                );
            }
        }
    }

    #[test]
    fn the_emulations_kernel_reproduces_every_recorded_lane() {
        kernel_reproduces_the_lanes(Bf16Kernel::Emulated);
    }

    #[test]
    fn the_instructions_kernel_reproduces_every_recorded_lane() {
        if !has_instruction() {
            eprintln!("skipped: this CPU has no AVX512-BF16 (the emulation's test covers the arithmetic)");
            return;
        }
        kernel_reproduces_the_lanes(Bf16Kernel::Instruction);
    }

    /// Reproducible operands over six decades, signs mixed, some zeros and some subnormal, and
    /// with `tiny` some near 10⁻²⁰ (for the emulation's flushing kernel).
    fn operand(len: usize, seed: u64, tiny: bool) -> Vec<f32> {
        let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        (0..len)
            .map(|i| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let unit = (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0;
                match i % 23 {
                    0 => 0.0,
                    11 => unit * 1e-39,
                    5 if tiny => unit * 1e-20,
                    _ => unit * 10f32.powi((state % 7) as i32 - 3),
                }
            })
            .collect()
    }

    /// Products of every tile edge (1–13 rows, 1–70 columns, odd and even inner dimensions, 0
    /// included), fresh and accumulated, contiguous and transposed, with and without values
    /// below 2⁻⁵⁰.
    fn products(kernel: Bf16Kernel) -> Vec<Vec<f32>> {
        let mut all = Vec::new();
        let shapes = [(1, 1, 1), (6, 64, 4), (7, 65, 3), (13, 70, 9), (5, 17, 256), (12, 1, 0), (3, 33, 37)];
        for (s, &(m, n, k)) in shapes.iter().chain(&shapes).enumerate() {
            let tiny = s >= shapes.len();
            let (a, b) = (operand(m * k, 2 * s as u64 + 1, tiny), operand(k * n, 2 * s as u64 + 2, tiny));
            let views = [
                (View::new(&a, m, k), View::new(&b, k, n)),
                (View::new(&a, k, m).t(), View::new(&b, n, k).t()),
            ];
            for (left, right) in views {
                let mut dst = operand(m * n, 99, tiny);
                super::super::product_bf16(kernel, &mut dst, false, left, right);
                all.push(dst.clone());
                super::super::product_bf16(kernel, &mut dst, true, left, right);
                all.push(dst);
            }
        }
        all
    }

    /// The emulation's plain kernel (no flushes) gives the flushing kernel's bits on operands
    /// without values below 2⁻⁵⁰, whose partial sums cannot be subnormal.
    #[test]
    fn leaving_the_flushes_out_changes_no_bit_where_no_sum_can_be_subnormal() {
        let (m, n, k) = (13, 70, 300);
        let (a, b) = (operand(m * k, 1, false), operand(k * n, 2, false));
        let (mut left, mut right) = (Vec::new(), Vec::new());
        let (pairs, left_steps, tiny_left) = pack_left(View::new(&a, m, k), &mut left, Bf16Kernel::Emulated);
        let ((_, stride), tiny_right) = pack_right(View::new(&b, k, n), &mut right, Bf16Kernel::Emulated);
        assert!(!tiny_left && !tiny_right);
        let run = |flushes: bool, accumulate: bool| {
            let mut dst = operand(m * n, 3, false);
            let packed = Packed {
                left: &left,
                left_steps,
                right: &right,
                rows: m,
                cols: n,
                pairs,
                stride,
                accumulate,
                flushes,
            };
            product(Bf16Kernel::Emulated, &mut dst, &packed);
            dst.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        for accumulate in [false, true] {
            assert_eq!(run(false, accumulate), run(true, accumulate), "accumulate: {accumulate}");
        }
    }

    /// The emulation compiled for AVX-512, for AVX2 and for any CPU, flushing or not, gives one
    /// result on ordinary operands of every tile edge, fresh and accumulated.
    #[test]
    fn every_width_of_the_emulation_gives_the_same_bits() {
        for (m, n, k) in [(13, 70, 300), (1, 1, 1), (7, 33, 5), (6, 64, 2)] {
            let (a, b) = (operand(m * k, 5, false), operand(k * n, 6, false));
            let (mut left, mut right) = (Vec::new(), Vec::new());
            let (pairs, left_steps, _) = pack_left(View::new(&a, m, k), &mut left, Bf16Kernel::Emulated);
            let ((_, stride), _) = pack_right(View::new(&b, k, n), &mut right, Bf16Kernel::Emulated);
            for accumulate in [false, true] {
                let packed = Packed {
                    left: &left,
                    left_steps,
                    right: &right,
                    rows: m,
                    cols: n,
                    pairs,
                    stride,
                    accumulate,
                    flushes: false,
                };
                let all = emulated::every_width(&operand(m * n, 7, false), &packed);
                for (name, bits) in &all[1..] {
                    assert_eq!(
                        bits, &all[0].1,
                        "{name} against {} ({m}×{n}×{k}, accumulate {accumulate})",
                        all[0].0
                    );
                }
            }
        }
    }

    #[test]
    fn the_two_kernels_give_the_same_bits_on_products_of_every_shape() {
        let emulated = products(Bf16Kernel::Emulated);
        // The products are the chain of lanes, element by element.
        assert!(emulated.iter().flatten().any(|v| *v != 0.0));
        if !has_instruction() {
            eprintln!("skipped: this CPU has no AVX512-BF16 to compare the emulation with");
            return;
        }
        let instruction = products(Bf16Kernel::Instruction);
        for (p, (e, i)) in emulated.iter().zip(&instruction).enumerate() {
            for (c, (x, y)) in e.iter().zip(i).enumerate() {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "product {p}, element {c}: {x} emulated, {y} by the instruction"
                );
            }
        }
    }
}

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
//! AMD EPYC (Zen 5), are the tests' vectors (`policies/tests/data/avx512-bf16/`).
//!
//! **Two kernels, one result.** The element's chain does not depend on how the product is cut
//! into tiles, so the instruction's kernel (tiles of [`INSTRUCTION_TILE`]) and the emulation
//! (f32 fused multiply-adds on the bf16 values, which give each step's single rounding exactly,
//! with the flushes done by hand) give the same bits; a test runs both on the same products.
//! [`kernel`] picks the instruction when the CPU has it, unless `FLEET_BF16=emulated` asks for
//! the emulation (to measure it, or to check the two agree on one machine).
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicU8, Ordering};

#[cfg(test)]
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

/// Whether this CPU has `VDPBF16PS` and it computes what the emulation computes: checked once
/// per process on 4,096 generated lanes (ordinary values, any bit patterns, cancelling
/// products), a few microseconds. The vectors the emulation was made from were recorded on one
/// CPU (a Zen 5); a CPU whose instruction rounds or orders otherwise is left to the emulation, so
/// its runs keep the bytes of every other CPU.
pub fn instruction_agrees() -> bool {
    static AGREES: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AGREES.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        if has_instruction() {
            let mut state = 0x2545_f491_4f6c_dd1d_u64;
            let mut next = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            };
            for record in 0..256 {
                let any_bits = record % 4 == 3;
                let mut draw = |scale: f32| {
                    let bits = next();
                    if any_bits {
                        bits as u32
                    } else {
                        ((bits >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0).mul_add(scale, 0.0).to_bits()
                    }
                };
                let src: [f32; 16] = std::array::from_fn(|_| f32::from_bits(draw(64.0)));
                let pair = |draw: &mut dyn FnMut(f32) -> u32| {
                    u32::from(to_bf16(f32::from_bits(draw(4.0))))
                        | (u32::from(to_bf16(f32::from_bits(draw(4.0)))) << 16)
                };
                let a: [u32; 16] = std::array::from_fn(|_| pair(&mut draw));
                let mut b: [u32; 16] = std::array::from_fn(|_| pair(&mut draw));
                if record % 8 == 5 {
                    // The two products of each lane cancel.
                    for (b, a) in b.iter_mut().zip(&a) {
                        *b = (a >> 16) | ((a & 0xffff) << 16) ^ 0x8000_0000;
                    }
                }
                // SAFETY: the CPU has AVX-512F and AVX512-BF16.
                let got = unsafe { instruction::lanes(&src, &a, &b) };
                for i in 0..16 {
                    let want = dot_pair(src[i], a[i], b[i]);
                    if got[i].to_bits() != want.to_bits() && !(got[i].is_nan() && want.is_nan()) {
                        return false;
                    }
                }
            }
            return true;
        }
        false
    })
}

/// The kernel this process computes bf16 products with: the instruction where the CPU has it
/// and it agrees with the emulation ([`instruction_agrees`]), the emulation elsewhere or when the
/// environment sets `FLEET_BF16=emulated` (read once), or what [`set_kernel`] chose.
pub fn kernel() -> Bf16Kernel {
    match CHOSEN.load(Ordering::Relaxed) {
        INSTRUCTION => Bf16Kernel::Instruction,
        EMULATED => Bf16Kernel::Emulated,
        _ => {
            let emulate = std::env::var("FLEET_BF16").is_ok_and(|v| v == "emulated");
            let chosen =
                if instruction_agrees() && !emulate { Bf16Kernel::Instruction } else { Bf16Kernel::Emulated };
            // A concurrent first call may have stored its own choice: both read the same
            // environment, so they agree.
            let _ = set_kernel(chosen);
            chosen
        }
    }
}

/// Makes `kernel` compute this process's bf16 products from now on (the bits are the same
/// either way: this is for measuring one against the other). The instruction is refused where
/// the CPU does not have it or it does not agree with the emulation.
pub fn set_kernel(kernel: Bf16Kernel) -> Result<(), crate::PolicyError> {
    if kernel == Bf16Kernel::Instruction && !has_instruction() {
        return Err(crate::PolicyError::Unsupported(
            "this CPU has no AVX512-BF16: its bf16 products are emulated",
        ));
    }
    if kernel == Bf16Kernel::Instruction && !instruction_agrees() {
        return Err(crate::PolicyError::Unsupported(
            "this CPU's VDPBF16PS does not compute what the emulation computes: its bf16 products are emulated",
        ));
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

mod pack;
#[cfg(test)]
use pack::transpose;
pub(crate) use pack::{pack_left, pack_right};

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

mod emulated;
#[cfg(target_arch = "x86_64")]
mod instruction;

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
        if !instruction_agrees() {
            // A CPU whose instruction is not the recorded one's: its products must be emulated.
            eprintln!(
                "this CPU's VDPBF16PS differs from the emulation (and the Zen 5 it was recorded on): it is not used"
            );
            assert_eq!(kernel(), Bf16Kernel::Emulated);
            assert!(set_kernel(Bf16Kernel::Instruction).is_err());
            // And the check is right that it differs: some recorded lane comes out otherwise.
            #[cfg(target_arch = "x86_64")]
            let differs = dot_records().iter().any(|r| {
                let (src, a, b) = (
                    std::array::from_fn(|i| r.src[i]),
                    std::array::from_fn(|i| r.a[i]),
                    std::array::from_fn(|i| r.b[i]),
                );
                // SAFETY: the CPU has the instruction (checked above).
                let got = unsafe { instruction::lanes(&src, &a, &b) };
                (0..16).any(|i| !same(got[i], r.result[i]))
            });
            #[cfg(target_arch = "x86_64")]
            assert!(differs, "the instruction reproduces every recorded lane, yet the check refused it");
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

    /// Ordinary operands of an `m × k` by `k × n` product (seeds `seed`, `seed + 1`), packed for
    /// the emulation.
    struct Operands {
        left: Vec<u32>,
        right: Vec<u32>,
        shape: (usize, usize),
        pairs: usize,
        left_steps: (usize, usize),
        stride: usize,
        tiny: bool,
    }

    impl Operands {
        fn new((m, n, k): (usize, usize, usize), seed: u64) -> Self {
            let (a, b) = (operand(m * k, seed, false), operand(k * n, seed + 1, false));
            let (mut left, mut right) = (Vec::new(), Vec::new());
            let (pairs, left_steps, tiny_left) =
                pack_left(View::new(&a, m, k), &mut left, Bf16Kernel::Emulated);
            let ((_, stride), tiny_right) = pack_right(View::new(&b, k, n), &mut right, Bf16Kernel::Emulated);
            Self { left, right, shape: (m, n), pairs, left_steps, stride, tiny: tiny_left || tiny_right }
        }

        fn packed(&self, accumulate: bool, flushes: bool) -> Packed<'_> {
            Packed {
                left: &self.left,
                left_steps: self.left_steps,
                right: &self.right,
                rows: self.shape.0,
                cols: self.shape.1,
                pairs: self.pairs,
                stride: self.stride,
                accumulate,
                flushes,
            }
        }
    }

    /// The emulation's plain kernel (no flushes) gives the flushing kernel's bits on operands
    /// without values below 2⁻⁵⁰, whose partial sums cannot be subnormal.
    #[test]
    fn leaving_the_flushes_out_changes_no_bit_where_no_sum_can_be_subnormal() {
        let (m, n, k) = (13, 70, 300);
        let operands = Operands::new((m, n, k), 1);
        assert!(!operands.tiny);
        let run = |flushes: bool, accumulate: bool| {
            let mut dst = operand(m * n, 3, false);
            product(Bf16Kernel::Emulated, &mut dst, &operands.packed(accumulate, flushes));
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
            let operands = Operands::new((m, n, k), 5);
            for accumulate in [false, true] {
                let all =
                    emulated::every_width(&operand(m * n, 7, false), &operands.packed(accumulate, false));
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
        if !instruction_agrees() {
            eprintln!(
                "skipped: this CPU has no AVX512-BF16 that agrees with the emulation to compare it with"
            );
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

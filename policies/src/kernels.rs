//! The arithmetic of [`BatchedMlp`](crate::BatchedMlp)'s training and inference passes, on plain
//! `f32` slices: per member and layer one matrix product with the bias folded into its
//! accumulator, activations applied in place, and the members run as rayon tasks.
//!
//! Each product is one single-threaded `gemm` call, so a member's numbers do not depend on how
//! many threads run the members: a run is byte-identical with `RAYON_NUM_THREADS=1` and `=2`.
//! candle's batched matmul, by contrast, loops over the members and splits each small product
//! across threads, which made two threads slower than one (BENCHMARKS.md, the learners).
//!
//! The bits do not depend on the CPU either: every element of a `gemm` product is one chain of
//! fused multiply-adds over at most [`DEPTH_BLOCK`] terms, the same with AVX2 and AVX-512, and the
//! products `gemm` would sum across its vector lanes are done by [`lanes`] in one order.
//!
//! This is the crate's only `unsafe`: the `gemm` call, whose bounds [`View::check`] and
//! [`product`] assert beforehand, and [`lanes`]' call of its FMA-compiled loop.
#![allow(unsafe_code)]

pub mod bf16;
mod lanes;
pub(crate) mod throughput;

use rayon::prelude::*;

/// The longest inner dimension handed to one `gemm` call. Up to it `gemm` sums the whole inner
/// dimension in one pass; beyond it the length of its passes depends on the CPU's cache sizes,
/// so longer products are cut here into passes of this length, each added to the result.
const DEPTH_BLOCK: usize = 512;

/// The activation after the last layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// Raw outputs (logits, or values fed to a loss that applies its own squashing).
    Linear,
    /// `tanh`, for actions in [−1, 1].
    Tanh,
    /// The logistic sigmoid, for probabilities.
    Sigmoid,
}

/// The arithmetic of the products.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Precision {
    /// f32 operands and f32 accumulation.
    #[default]
    F32,
    /// bf16 operands with f32 accumulation, as AVX512-BF16's `VDPBF16PS` computes them: with the
    /// instruction where the CPU has it, emulated bit for bit elsewhere (slower than `F32` there),
    /// so a run gives the same bytes on every CPU ([`crate::bf16`] says how the sums are ordered).
    Bf16,
    /// The fastest of the two on this CPU: `Bf16` where it has AVX512-BF16 (and the instruction
    /// agrees with the emulation), else `F32`. Its
    /// runs' bytes depend on the CPU; `summary.json` records the precision it chose.
    Auto,
}

impl Precision {
    /// The precision the products run in: `Auto` resolved for this CPU, the others as they are.
    pub fn resolve(self) -> Precision {
        match self {
            Precision::Auto if bf16::instruction_agrees() => Precision::Bf16,
            Precision::Auto => Precision::F32,
            other => other,
        }
    }
}

thread_local! {
    /// Each thread's packed bf16 operands of a product.
    static PACKED: std::cell::RefCell<(Vec<u32>, Vec<u32>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// A matrix over a slice, with row and column strides (a transpose swaps them).
#[derive(Clone, Copy, Debug)]
pub(crate) struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> View<'a> {
    /// `data` as a row-major `rows × cols` matrix.
    pub(crate) fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self { data, rows, cols, row_stride: cols, col_stride: 1 }
    }

    /// The transpose, without moving data.
    pub(crate) fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    /// Columns `[first, first + len)`.
    fn columns(self, first: usize, len: usize) -> Self {
        Self { data: &self.data[(first * self.col_stride).min(self.data.len())..], cols: len, ..self }
    }

    /// Rows `[first, first + len)`.
    fn rows_from(self, first: usize, len: usize) -> Self {
        Self { data: &self.data[(first * self.row_stride).min(self.data.len())..], rows: len, ..self }
    }

    /// Panics unless every element the view addresses lies in its slice.
    fn check(&self) {
        if self.rows > 0 && self.cols > 0 {
            let last = (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride;
            assert!(last < self.data.len(), "invariant: a {}×{} view fits its slice", self.rows, self.cols);
        }
    }
}

#[cfg(test)]
thread_local! {
    /// Floating-point operations of the products this thread ran, for the tests that check the
    /// learners' counts of them.
    pub(crate) static PRODUCT_FLOPS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// [`product`] in `precision`.
pub(crate) fn product_in(precision: Precision, dst: &mut [f32], accumulate: bool, a: View<'_>, b: View<'_>) {
    match precision.resolve() {
        Precision::F32 => product(dst, accumulate, a, b),
        _ => product_bf16(bf16::kernel(), dst, accumulate, a, b),
    }
}

/// `dst = a · b` (`accumulate`: `dst += a · b`) in bf16 with `kernel`, `dst` row-major.
pub(crate) fn product_bf16(
    kernel: bf16::Bf16Kernel,
    dst: &mut [f32],
    accumulate: bool,
    a: View<'_>,
    b: View<'_>,
) {
    #[cfg(test)]
    PRODUCT_FLOPS.with(|f| f.set(f.get() + 2 * (a.rows * a.cols * b.cols) as u64));
    assert_eq!(a.cols, b.rows, "invariant: inner dimensions agree");
    PACKED.with_borrow_mut(|(left, right)| {
        let (pairs, left_steps, tiny_left) = bf16::pack_left(a, left, kernel);
        let ((_, stride), tiny_right) = bf16::pack_right(b, right, kernel);
        let flushes = tiny_left || tiny_right;
        let packed = bf16::Packed {
            left,
            left_steps,
            right,
            rows: a.rows,
            cols: b.cols,
            pairs,
            stride,
            accumulate,
            flushes,
        };
        bf16::product(kernel, dst, &packed);
    });
}

/// `dst = a · b` (`accumulate`: `dst += a · b`), with `dst` row-major `a.rows × b.cols`.
pub(crate) fn product(dst: &mut [f32], accumulate: bool, a: View<'_>, b: View<'_>) {
    #[cfg(test)]
    PRODUCT_FLOPS.with(|f| f.set(f.get() + 2 * (a.rows * a.cols * b.cols) as u64));
    assert_eq!(a.cols, b.rows, "invariant: inner dimensions agree");
    assert_eq!(dst.len(), a.rows * b.cols, "invariant: the destination is a.rows × b.cols");
    a.check();
    b.check();
    let (m, n, k) = (a.rows, b.cols, a.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    if let Some(route) = lanes::route(a, b) {
        lanes::compute(route, dst, accumulate, a, b);
        return;
    }
    let mut depth = 0;
    while depth < k {
        let len = DEPTH_BLOCK.min(k - depth);
        let (a_part, b_part) = (a.columns(depth, len), b.rows_from(depth, len));
        gemm_call(dst, accumulate || depth > 0, a_part, b_part);
        depth += len;
    }
}

/// One `gemm` call: `dst = a · b` (`accumulate`: `dst += a · b`), checked by [`product`].
fn gemm_call(dst: &mut [f32], accumulate: bool, a: View<'_>, b: View<'_>) {
    let (m, n, k) = (a.rows, b.cols, a.cols);
    a.check();
    b.check();
    // SAFETY: `dst` holds exactly m·n contiguous elements with row stride n (asserted by
    // `product`); `check` proved that every element of `a` (m × k) and `b` (k × n) under their
    // strides lies inside their slices; the three slices are distinct borrows (one mutable), so
    // they do not alias.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// One member's parameters: per layer its `in × out` weights and `out` biases.
pub(crate) struct MemberParams<'a> {
    pub weights: Vec<&'a [f32]>,
    pub biases: Vec<&'a [f32]>,
}

/// Layer widths (input, hidden…, output), the head of a network and its products' precision.
#[derive(Clone, Copy)]
pub(crate) struct Shape<'a> {
    pub sizes: &'a [usize],
    pub head: Head,
    pub precision: Precision,
}

/// Forward pass of one member on `x` (`batch × sizes[0]`): writes every layer's output after
/// its activation into `outputs[l]` (`batch × sizes[l + 1]`).
fn forward_member(shape: Shape<'_>, params: &MemberParams<'_>, x: &[f32], outputs: &mut [&mut [f32]]) {
    let layers = shape.sizes.len() - 1;
    let batch = x.len() / shape.sizes[0];
    for l in 0..layers {
        let (fan_in, fan_out) = (shape.sizes[l], shape.sizes[l + 1]);
        let (before, rest) = outputs.split_at_mut(l);
        let out = &mut *rest[0];
        let input = if l == 0 { x } else { &*before[l - 1] };
        let (x, w) = (View::new(input, batch, fan_in), View::new(params.weights[l], fan_in, fan_out));
        product_in(shape.precision, out, false, x, w);
        // The bias joins the activation's pass, while the product's output is still in cache.
        let bias = params.biases[l];
        if l + 1 < layers {
            add_and_activate(out, bias, |z| z.max(0.0));
        } else {
            match shape.head {
                Head::Linear => add_and_activate(out, bias, |z| z),
                Head::Tanh => add_and_activate(out, bias, f32::tanh),
                Head::Sigmoid => add_and_activate(out, bias, |z| flush(1.0 / (1.0 + (-z).exp()))),
            }
        }
    }
}

/// `out[i][j] = f(out[i][j] + bias[j])` for every row i.
fn add_and_activate(out: &mut [f32], bias: &[f32], f: impl Fn(f32) -> f32) {
    for row in out.chunks_exact_mut(bias.len()) {
        row.iter_mut().zip(bias).for_each(|(v, b)| *v = f(*v + b));
    }
}

/// Every member's batch is cut into this many row blocks, each its own task: rows are independent
/// through a forward and a backward pass, so the blocks need no synchronization, and two blocks
/// per member balance five members over two threads (3 : 2 otherwise). The cut does not depend
/// on the number of threads, so neither do the results.
const ROW_BLOCKS: usize = 2;

/// Rows `[start, end)` of block `block` of a batch of `batch` rows.
fn block_rows(batch: usize, block: usize) -> (usize, usize) {
    let per = batch.div_ceil(ROW_BLOCKS);
    ((block * per).min(batch), ((block + 1) * per).min(batch))
}

/// The forward pass of all members. `x` is `[K, B, in]`, or `[B, in]` shared by all members;
/// writes every layer's activated output into `outputs`, `[K, B, width]` each (the last is the
/// network's), reusing their allocations.
pub(crate) fn forward(
    shape: Shape<'_>,
    params: &[MemberParams<'_>],
    x: &[f32],
    shared: bool,
    outputs: &mut Vec<Vec<f32>>,
) {
    let members = params.len();
    let in_width = shape.sizes[0];
    let per_member = if shared { x.len() } else { x.len() / members };
    let batch = per_member / in_width;
    resize_all(outputs, shape.sizes[1..].iter().map(|w| members * batch * w));
    let mut tasks = block_chunks(outputs, &shape.sizes[1..], members, batch);
    for_each_task(&mut tasks, |task, outs| {
        let (k, block) = (task / ROW_BLOCKS, task % ROW_BLOCKS);
        let (start, end) = block_rows(batch, block);
        let xk = if shared { x } else { &x[k * per_member..(k + 1) * per_member] };
        forward_member(shape, &params[k], &xk[start * in_width..end * in_width], outs);
    });
}

/// Gives `buffers` the lengths `lens`, keeping allocations (contents are overwritten by the
/// caller).
fn resize_all(buffers: &mut Vec<Vec<f32>>, lens: impl ExactSizeIterator<Item = usize>) {
    buffers.resize_with(lens.len(), Vec::new);
    for (buffer, len) in buffers.iter_mut().zip(lens) {
        buffer.resize(len, 0.0);
    }
}

thread_local! {
    /// Each thread's ∂z and ∂h of the rows it is differentiating, kept between calls.
    static SCRATCH: std::cell::RefCell<(Vec<f32>, Vec<f32>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// What [`backward`] reads of one forward pass.
pub(crate) struct Activations<'a> {
    /// The network's input, as given to [`forward`].
    pub x: &'a [f32],
    /// Whether `x` is shared by all members.
    pub shared: bool,
    /// [`forward`]'s outputs.
    pub outputs: &'a [Vec<f32>],
}

/// Gradients of every member's parameters given ∂loss/∂output `d_output` (`[K, B, out]`), written
/// into `grads` in the order weights of every layer (`[K, in, out]`), then biases (`[K, out]`),
/// reusing its allocations; `partial` holds the row blocks' shares before they are summed.
///
/// For z = h·W + 1·b and h′ = relu(z): ∂W = hᵀ·∂z, ∂b = 1ᵀ·∂z, ∂h = ∂z·Wᵀ, ∂z = ∂h′ ⊙ [h′ > 0];
/// the heads' derivatives are 1 − y² (tanh) and y(1 − y) (sigmoid).
pub(crate) fn backward(
    shape: Shape<'_>,
    params: &[MemberParams<'_>],
    acts: &Activations<'_>,
    d_output: &[f32],
    grads: &mut Vec<Vec<f32>>,
    partial: &mut Vec<Vec<f32>>,
) {
    let members = params.len();
    let layers = shape.sizes.len() - 1;
    let in_width = shape.sizes[0];
    let per_member = if acts.shared { acts.x.len() } else { acts.x.len() / members };
    let batch = per_member / in_width;
    let weight_lens = shape.sizes.windows(2).map(|p| p[0] * p[1]);
    let bias_lens = shape.sizes[1..].iter().copied();
    let lens: Vec<usize> = weight_lens.chain(bias_lens).collect();
    // Block 0 of every member writes into `grads`, the other blocks into `partial`.
    resize_all(grads, lens.iter().map(|n| members * n));
    resize_all(partial, lens.iter().map(|n| (ROW_BLOCKS - 1) * members * n));
    let mut tasks: Vec<Vec<&mut [f32]>> = (0..members * ROW_BLOCKS).map(|_| Vec::new()).collect();
    for ((total, shares), n) in grads.iter_mut().zip(partial.iter_mut()).zip(&lens) {
        for (k, chunk) in total.chunks_exact_mut((*n).max(1)).enumerate().take(members) {
            tasks[k * ROW_BLOCKS].push(chunk);
        }
        let mut chunks = shares.chunks_exact_mut((*n).max(1));
        for k in 0..members {
            for block in 1..ROW_BLOCKS {
                tasks[k * ROW_BLOCKS + block].push(chunks.next().expect("invariant: one share per block"));
            }
        }
    }
    let out_width = shape.sizes[layers];
    for_each_task(&mut tasks, |task, grads| {
        let (k, block) = (task / ROW_BLOCKS, task % ROW_BLOCKS);
        let (start, end) = block_rows(batch, block);
        let rows = end - start;
        let (dw, db) = grads.split_at_mut(layers);
        let xk = if acts.shared { acts.x } else { &acts.x[k * per_member..(k + 1) * per_member] };
        let x = &xk[start * in_width..end * in_width];
        let activation = |l: usize| -> &[f32] {
            let width = shape.sizes[l + 1];
            &acts.outputs[l][(k * batch + start) * width..(k * batch + end) * width]
        };
        let y = activation(layers - 1);
        let g = &d_output[(k * batch + start) * out_width..(k * batch + end) * out_width];
        SCRATCH.with_borrow_mut(|(dz, dh)| {
            dz.clear();
            match shape.head {
                Head::Linear => dz.extend(g.iter().map(|g| flush(*g))),
                Head::Tanh => dz.extend(g.iter().zip(y).map(|(g, y)| flush(g * (1.0 - y * y)))),
                Head::Sigmoid => dz.extend(g.iter().zip(y).map(|(g, y)| flush(g * y * (1.0 - y)))),
            }
            for l in (0..layers).rev() {
                let (fan_in, fan_out) = (shape.sizes[l], shape.sizes[l + 1]);
                let h = if l == 0 { x } else { activation(l - 1) };
                product_in(
                    shape.precision,
                    dw[l],
                    false,
                    View::new(h, rows, fan_in).t(),
                    View::new(dz, rows, fan_out),
                );
                db[l].fill(0.0);
                for row in dz.chunks_exact(fan_out) {
                    db[l].iter_mut().zip(row).for_each(|(s, v)| *s += v);
                }
                if l > 0 {
                    dh.resize(rows * fan_in, 0.0);
                    let w = View::new(params[k].weights[l], fan_in, fan_out).t();
                    product_in(shape.precision, dh, false, View::new(dz, rows, fan_out), w);
                    // h is relu(z) ≥ 0, so [h > 0] is relu′(z). A product with the 0/1 mask, not
                    // a branch: the signs are random, and the branchy loop took a fifth of a step.
                    dh.iter_mut().zip(h).for_each(|(d, h)| *d = flush(*d * f32::from(u8::from(*h > 0.0))));
                    std::mem::swap(dz, dh);
                }
            }
        });
    });
    // The blocks' shares, summed in block order.
    drop(tasks);
    let mut sums: Vec<(&mut [f32], &[f32], usize)> = Vec::new();
    for ((total, shares), n) in grads.iter_mut().zip(partial.iter()).zip(&lens) {
        let per_member = (ROW_BLOCKS - 1) * n;
        for (k, member) in total.chunks_exact_mut((*n).max(1)).enumerate().take(members) {
            sums.push((member, &shares[k * per_member..(k + 1) * per_member], *n));
        }
    }
    for_each_task(&mut sums, |_, (total, shares, n)| {
        for share in shares.chunks_exact((*n).max(1)) {
            total.iter_mut().zip(share).for_each(|(t, s)| *t += s);
        }
    });
}

/// `v`, or 0 if it is subnormal. Saturated sigmoids and their gradients produce subnormal
/// numbers, and arithmetic on them is two orders of magnitude slower on x86: without this, a
/// training step slowed from 9 to 18 ms over half a minute of training. Flushing them here,
/// rather than setting the CPU's flush-to-zero mode, keeps the floating-point environment
/// Rust assumes.
#[inline]
pub(crate) fn flush(v: f32) -> f32 {
    if v.abs() < f32::MIN_POSITIVE { 0.0 } else { v }
}

/// Runs `f` on every task: as rayon tasks when the pool has more than one thread, else on the
/// calling thread (handing work to a single pool thread and waiting only adds latency).
fn for_each_task<T: Send>(tasks: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
    if rayon::current_num_threads() > 1 {
        tasks.par_iter_mut().enumerate().for_each(|(i, task)| f(i, task));
    } else {
        tasks.iter_mut().enumerate().for_each(|(i, task)| f(i, task));
    }
}

/// Splits each `[K, B, width]` buffer (`widths[l]` for `buffers[l]`) into its K × [`ROW_BLOCKS`]
/// row blocks and regroups them per task: `result[k * ROW_BLOCKS + block][l]`.
fn block_chunks<'b>(
    buffers: &'b mut [Vec<f32>],
    widths: &[usize],
    members: usize,
    batch: usize,
) -> Vec<Vec<&'b mut [f32]>> {
    let mut tasks: Vec<Vec<&mut [f32]>> =
        (0..members * ROW_BLOCKS).map(|_| Vec::with_capacity(buffers.len())).collect();
    for (buffer, width) in buffers.iter_mut().zip(widths) {
        let mut rest: &mut [f32] = buffer;
        for k in 0..members {
            for block in 0..ROW_BLOCKS {
                let (start, end) = block_rows(batch, block);
                let (chunk, tail) = std::mem::take(&mut rest).split_at_mut((end - start) * width);
                tasks[k * ROW_BLOCKS + block].push(chunk);
                rest = tail;
            }
        }
    }
    tasks
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        out
    }

    #[test]
    fn products_with_transposes_and_accumulation_match_the_definition() {
        let (m, k, n) = (3, 4, 5);
        let a: Vec<f32> = (0..m * k).map(|v| v as f32 * 0.5 - 2.0).collect();
        let b: Vec<f32> = (0..k * n).map(|v| (v as f32).sin()).collect();
        let want = naive(&a, &b, m, k, n);

        let mut dst = vec![7.0; m * n];
        product(&mut dst, false, View::new(&a, m, k), View::new(&b, k, n));
        assert!(dst.iter().zip(&want).all(|(p, q)| (p - q).abs() < 1e-5), "{dst:?} vs {want:?}");

        product(&mut dst, true, View::new(&a, m, k), View::new(&b, k, n));
        assert!(dst.iter().zip(&want).all(|(p, q)| (p - 2.0 * q).abs() < 1e-4));

        // aᵀ stored as k × m, bᵀ stored as n × k: (aᵀ)ᵀ · (bᵀ)ᵀ = a · b.
        let at: Vec<f32> = (0..k * m).map(|idx| a[(idx % m) * k + idx / m]).collect();
        let bt: Vec<f32> = (0..n * k).map(|idx| b[(idx % k) * n + idx / k]).collect();
        product(&mut dst, false, View::new(&at, k, m).t(), View::new(&bt, n, k).t());
        assert!(dst.iter().zip(&want).all(|(p, q)| (p - q).abs() < 1e-5));
    }

    /// `x` rounded to bf16, as an f32.
    fn round_bf16(x: f32) -> f32 {
        f32::from_bits(u32::from(bf16::to_bf16(x)) << 16)
    }

    #[test]
    fn bf16_rounding_keeps_eight_significant_bits_to_nearest_even() {
        assert_eq!(round_bf16(1.0), 1.0);
        // 1 + 2⁻⁸ lies halfway between bf16 neighbours 1 and 1 + 2⁻⁷: ties go to the even one.
        assert_eq!(round_bf16(1.0 + 2f32.powi(-8)), 1.0);
        assert_eq!(round_bf16(1.0 + 3.0 * 2f32.powi(-8)), 1.0 + 2.0 * 2f32.powi(-7));
        assert_eq!(round_bf16(1.0 + 2f32.powi(-8) + 2f32.powi(-20)), 1.0 + 2f32.powi(-7));
        assert_eq!(round_bf16(-1.5), -1.5, "a bf16 value is kept");
        assert!(round_bf16(f32::NAN).is_nan());
        assert_eq!(round_bf16(f32::MAX), f32::INFINITY, "beyond bf16's largest finite value");
        assert_eq!(round_bf16(-1e-40).to_bits(), 0x8000_0000, "a subnormal is a zero of its sign");
        let mut r = 0x1234_5678u32;
        for _ in 0..10_000 {
            r = r.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let x = f32::from_bits(r & 0x7f7f_ffff) * if r & 1 == 0 { 1.0 } else { -1.0 };
            if !x.is_normal() {
                continue; // subnormals keep fewer significant bits
            }
            let y = round_bf16(x);
            assert_eq!(y.to_bits() & 0xffff, 0, "a bf16 value");
            assert!((y - x).abs() <= x.abs() * 2f32.powi(-8), "{x} → {y}: within half a bf16 ulp");
        }
    }

    #[test]
    fn bf16_products_are_within_bf16s_error_bound_and_are_the_pairs_chain() {
        let (m, k, n) = (9, 301, 7);
        let mut r = 0x9e37_79b9u32;
        let mut draw = || {
            r = r.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (r >> 8) as f32 / (1u32 << 24) as f32 * 4.0 - 2.0
        };
        let a: Vec<f32> = (0..m * k).map(|_| draw()).collect();
        let b: Vec<f32> = (0..k * n).map(|_| draw()).collect();
        let mut dst = vec![0.0; m * n];
        product_in(Precision::Bf16, &mut dst, false, View::new(&a, m, k), View::new(&b, k, n));
        for i in 0..m {
            for j in 0..n {
                let exact: f64 = (0..k).map(|p| f64::from(a[i * k + p]) * f64::from(b[p * n + j])).sum();
                let scale: f64 = (0..k).map(|p| f64::from((a[i * k + p] * b[p * n + j]).abs())).sum();
                // Each operand is off by at most 2⁻⁸ of itself, so each product by 2·2⁻⁸ + 2⁻¹⁶;
                // the f32 sum of k terms adds at most k·2⁻²⁴ of their magnitude.
                let bound = scale * (2.0 * 2f64.powi(-8) + 2f64.powi(-16) + k as f64 * 2f64.powi(-24));
                let got = f64::from(dst[i * n + j]);
                assert!((got - exact).abs() <= bound, "({i}, {j}): {got} vs {exact}, bound {bound}");
                // Bit for bit, the chain of the instruction's lanes over the pairs, the odd
                // element of the last (k is odd) a zero.
                let element = |x: &[f32], p: usize| x.get(p).copied().unwrap_or(0.0);
                let row: Vec<f32> = (0..k).map(|p| a[i * k + p]).collect();
                let column: Vec<f32> = (0..k).map(|p| b[p * n + j]).collect();
                let pair = |x: &[f32], p: usize| {
                    u32::from(bf16::to_bf16(element(x, 2 * p)))
                        | (u32::from(bf16::to_bf16(element(x, 2 * p + 1))) << 16)
                };
                let chain = (0..k.div_ceil(2))
                    .fold(0.0, |acc, p| bf16::dot_pair(acc, pair(&row, p), pair(&column, p)));
                assert_eq!(dst[i * n + j].to_bits(), chain.to_bits(), "({i}, {j})");
            }
        }
        // Transposed views are rounded as they are addressed.
        let at: Vec<f32> = (0..k * m).map(|idx| a[(idx % m) * k + idx / m]).collect();
        let bt: Vec<f32> = (0..n * k).map(|idx| b[(idx % k) * n + idx / k]).collect();
        let mut t_dst = vec![0.0; m * n];
        product_in(Precision::Bf16, &mut t_dst, false, View::new(&at, k, m).t(), View::new(&bt, n, k).t());
        assert_eq!(t_dst, dst);
        // Accumulating adds the chain onto the destination's values.
        let mut twice = dst.clone();
        product_in(Precision::Bf16, &mut twice, true, View::new(&a, m, k), View::new(&b, k, n));
        assert!(twice.iter().zip(&dst).all(|(t, d)| (t - 2.0 * d).abs() <= 1e-3 * d.abs().max(1.0)));
        assert_ne!(twice, dst);
        // And bf16 differs from f32 on these operands: the rounding is not skipped.
        let mut plain = vec![0.0; m * n];
        product(&mut plain, false, View::new(&a, m, k), View::new(&b, k, n));
        assert_ne!(plain, dst);
    }

    /// The packing reuses each thread's buffers without zeroing them: what an earlier product
    /// left there (infinities here, whose product with a zero is NaN) must not reach a later one,
    /// in any layout of the operands, with either kernel.
    #[test]
    fn bf16_products_do_not_depend_on_the_products_before_them() {
        let (m, k, n) = (5, 7, 9);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.91).cos()).collect();
        let at: Vec<f32> = (0..k * m).map(|idx| a[(idx % m) * k + idx / m]).collect();
        let bt: Vec<f32> = (0..n * k).map(|idx| b[(idx % k) * n + idx / k]).collect();
        let small = |kernel: bf16::Bf16Kernel| -> Vec<Vec<f32>> {
            let views = [
                (View::new(&a, m, k), View::new(&b, k, n)),
                (View::new(&at, k, m).t(), View::new(&b, k, n)),
                (View::new(&a, m, k), View::new(&bt, n, k).t()),
            ];
            views
                .iter()
                .map(|(x, y)| {
                    let mut dst = vec![0.0; m * n];
                    product_bf16(kernel, &mut dst, false, *x, *y);
                    dst
                })
                .collect()
        };
        let mut kernels = vec![bf16::Bf16Kernel::Emulated];
        if bf16::kernel() == bf16::Bf16Kernel::Instruction {
            kernels.push(bf16::Bf16Kernel::Instruction);
        }
        for kernel in kernels {
            let small = &small;
            let (fresh, after) = std::thread::scope(|scope| {
                let fresh = scope.spawn(move || small(kernel)).join().expect("fresh thread");
                let after = scope
                    .spawn(move || {
                        let big = 64;
                        let inf = vec![f32::INFINITY; big * big];
                        let mut dst = vec![0.0; big * big];
                        for (x, y) in [
                            (View::new(&inf, big, big), View::new(&inf, big, big)),
                            (View::new(&inf, big, big).t(), View::new(&inf, big, big).t()),
                        ] {
                            product_bf16(kernel, &mut dst, false, x, y);
                        }
                        small(kernel)
                    })
                    .join()
                    .expect("reused thread");
                (fresh, after)
            });
            assert!(fresh.iter().flatten().all(|v| v.is_finite()));
            for (f, r) in fresh.iter().zip(&after) {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(f), bits(r), "{}", kernel.name());
            }
        }
    }

    #[test]
    fn subnormal_numbers_are_flushed_to_zero() {
        assert_eq!(flush(1e-40).to_bits(), 0);
        assert_eq!(flush(-1e-40), 0.0);
        assert_eq!(flush(1e-30), 1e-30);
        assert_eq!(flush(-3.5), -3.5);
        // A saturated sigmoid head gives exactly 0, not the subnormal 1 / (1 + e^88).
        let shape = Shape { sizes: &[1, 1], head: Head::Sigmoid, precision: Precision::F32 };
        let params = [MemberParams { weights: vec![&[1.0][..]], biases: vec![&[-88.0][..]] }];
        let mut outputs = Vec::new();
        forward(shape, &params, &[0.0], true, &mut outputs);
        assert_eq!(outputs[0], vec![0.0]);
    }

    #[test]
    #[should_panic(expected = "fits its slice")]
    fn a_view_past_its_slice_is_refused() {
        let a = vec![0.0; 5];
        let b = vec![0.0; 6];
        let mut dst = vec![0.0; 4];
        product(&mut dst, false, View::new(&a, 2, 3), View::new(&b, 3, 2));
    }
}

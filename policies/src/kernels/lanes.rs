//! The products whose every element is a dot product summed across SIMD lanes, done in one order
//! on every CPU.
//!
//! `gemm` computes most products as outer-product updates: each element of the result is one
//! chain of fused multiply-adds over the inner dimension, whatever the vector width, so AVX2 and
//! AVX-512 give the same bits. Two of its paths differ: when the left operand's rows and the
//! right operand's columns are both contiguous and the result is small (at most 256 elements) or
//! a single row or column, it accumulates each element in as many partial sums as the vector has
//! lanes and adds them at the end — 8 lanes with AVX2, 16 with AVX-512, so two different
//! roundings. A safety critic's value head (one output per row) takes that path.
//!
//! [`route`] tells those calls apart by `gemm`'s own dispatch rules (gemm-common 0.19) and
//! [`compute`] does them here, in the order of `gemm`'s AVX2 kernels on every CPU: a run's
//! outputs stay what they were on AVX2 machines and become the same on AVX-512 ones.

use super::View;

/// The lanes of an AVX2 vector of f32: the order of every sum in this module.
const LANES: usize = 8;

/// `gemm`'s horizontal kernels sum the inner dimension in blocks of this many.
const HORIZONTAL_BLOCK: usize = 1024;

/// How `gemm` would compute a product with lane-reduced dot products.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Route {
    /// The horizontal kernels: per element 8 lane sums, reduced pairwise.
    Horizontal,
    /// The row-major matrix–vector kernel: per element 8 × 8 lane sums, reduced as a tree, then
    /// the lanes in order.
    RowMajorGemv,
}

/// Whether `gemm` (dst row-major `m × n`, i.e. column stride 1 and row stride n) would compute
/// `a · b` (`m × k` by `k × n`, `k > 0`) along a lane-reduced path, and which.
pub(super) fn route(a: View<'_>, b: View<'_>) -> Option<Route> {
    let (m, n, k) = (a.rows, b.cols, a.cols);
    let (lhs_cs, lhs_rs, rhs_cs, rhs_rs) = (a.col_stride, a.row_stride, b.col_stride, b.row_stride);
    let (dst_cs, dst_rs) = (1, n);
    let dots = lhs_cs == 1 && rhs_rs == 1;
    if dots && m * n <= 16 * 16 {
        return Some(Route::Horizontal);
    }
    if k <= 2 {
        return None;
    }
    if n <= 1 && lhs_rs == 1 && dst_rs == 1 {
        return None;
    }
    if n <= 1 && dots {
        return Some(Route::RowMajorGemv);
    }
    if m <= 1 && rhs_cs == 1 && dst_cs == 1 {
        return None;
    }
    if m <= 1 && dots {
        return Some(Route::RowMajorGemv);
    }
    None
}

/// `dst = a · b` (`accumulate`: `dst += a · b`) along `route`, `dst` row-major `a.rows × b.cols`.
pub(super) fn compute(route: Route, dst: &mut [f32], accumulate: bool, a: View<'_>, b: View<'_>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA, the features `compute_fma` is compiled for.
        unsafe { compute_fma(route, dst, accumulate, a, b) };
        return;
    }
    compute_any(route, dst, accumulate, a, b);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn compute_fma(route: Route, dst: &mut [f32], accumulate: bool, a: View<'_>, b: View<'_>) {
    compute_any(route, dst, accumulate, a, b);
}

/// The arithmetic, the same with or without hardware FMA (`mul_add` is fused either way).
#[inline(always)]
fn compute_any(route: Route, dst: &mut [f32], accumulate: bool, a: View<'_>, b: View<'_>) {
    let (m, n, k) = (a.rows, b.cols, a.cols);
    for i in 0..m {
        let row = &a.data[i * a.row_stride..i * a.row_stride + k];
        for j in 0..n {
            let column = &b.data[j * b.col_stride..j * b.col_stride + k];
            let out = &mut dst[i * n + j];
            match route {
                Route::Horizontal => horizontal(out, accumulate, row, column),
                Route::RowMajorGemv => {
                    let sum = row_major_gemv(row, column);
                    *out = if accumulate { sum + *out } else { sum };
                }
            }
        }
    }
}

/// One element as `gemm`'s AVX2 horizontal kernel computes it.
#[inline(always)]
fn horizontal(out: &mut f32, accumulate: bool, x: &[f32], y: &[f32]) {
    let mut first = true;
    for (xs, ys) in x.chunks(HORIZONTAL_BLOCK).zip(y.chunks(HORIZONTAL_BLOCK)) {
        let mut acc = [0.0f32; LANES];
        let (x_chunks, y_chunks) = (xs.chunks_exact(LANES), ys.chunks_exact(LANES));
        let (x_rest, y_rest) = (x_chunks.remainder(), y_chunks.remainder());
        for (xs, ys) in x_chunks.zip(y_chunks) {
            for l in 0..LANES {
                acc[l] = xs[l].mul_add(ys[l], acc[l]);
            }
        }
        if !x_rest.is_empty() {
            // A masked load: the missing lanes multiply zeros.
            for l in 0..LANES {
                let (x, y) = if l < x_rest.len() { (x_rest[l], y_rest[l]) } else { (0.0, 0.0) };
                acc[l] = x.mul_add(y, acc[l]);
            }
        }
        let halves = [acc[0] + acc[4], acc[1] + acc[5], acc[2] + acc[6], acc[3] + acc[7]];
        let sum = (halves[0] + halves[2]) + (halves[1] + halves[3]);
        *out = if first && !accumulate { sum } else { 1.0f32.mul_add(sum, *out) };
        first = false;
    }
}

/// One element's sum as `gemm`'s AVX2 row-major matrix–vector kernel computes it.
#[inline(always)]
fn row_major_gemv(x: &[f32], y: &[f32]) -> f32 {
    let k = x.len();
    let (k_lanes, k_blocks) = (k / LANES * LANES, k / (8 * LANES) * (8 * LANES));
    let mut acc = [[0.0f32; LANES]; 8];
    let mut depth = 0;
    while depth < k_blocks {
        let (xs, ys) = (&x[depth..depth + 8 * LANES], &y[depth..depth + 8 * LANES]);
        for (v, acc) in acc.iter_mut().enumerate() {
            for (l, acc) in acc.iter_mut().enumerate() {
                *acc = xs[v * LANES + l].mul_add(ys[v * LANES + l], *acc);
            }
        }
        depth += 8 * LANES;
    }
    let add = |p: [f32; LANES], q: [f32; LANES]| std::array::from_fn::<f32, LANES, _>(|l| p[l] + q[l]);
    let (a01, a23, a45, a67) =
        (add(acc[0], acc[1]), add(acc[2], acc[3]), add(acc[4], acc[5]), add(acc[6], acc[7]));
    let mut lanes = add(add(a01, a23), add(a45, a67));
    while depth < k_lanes {
        for (l, acc) in lanes.iter_mut().enumerate() {
            *acc = x[depth + l].mul_add(y[depth + l], *acc);
        }
        depth += LANES;
    }
    let mut sum = lanes[0];
    for lane in &lanes[1..] {
        sum += lane;
    }
    for d in depth..k {
        sum = x[d].mul_add(y[d], sum);
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::super::{View, gemm_call, product};
    use super::{Route, route};

    /// Reproducible operands with magnitudes over six decades, signs mixed, some zeros.
    fn operand(len: usize, seed: u64) -> Vec<f32> {
        let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        (0..len)
            .map(|i| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let unit = (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0;
                if i % 17 == 0 { 0.0 } else { unit * 10f32.powi((state % 7) as i32 - 3) }
            })
            .collect()
    }

    /// The lane-reduced shapes `(m, n, k)`: a row-major left operand and a right operand whose
    /// columns are contiguous.
    const SHAPES: [(usize, usize, usize); 9] = [
        (256, 1, 256),
        (50, 1, 256),
        (16, 16, 37),
        (3, 5, 1030),
        (1, 1, 7),
        (300, 1, 256),
        (512, 1, 71),
        (1, 300, 130),
        (1, 257, 600),
    ];

    /// Every shape's product (fresh and accumulated onto a first product), through `compute`.
    fn products(compute: impl Fn(&mut [f32], bool, View<'_>, View<'_>)) -> Vec<Vec<f32>> {
        let mut all = Vec::new();
        for (s, &(m, n, k)) in SHAPES.iter().enumerate() {
            let (a, b) = (operand(m * k, 2 * s as u64), operand(k * n, 2 * s as u64 + 1));
            let (a, b) = (View::new(&a, m, k), View::new(&b, n, k).t());
            let mut dst = vec![0.0; m * n];
            compute(&mut dst, false, a, b);
            all.push(dst.clone());
            compute(&mut dst, true, a, b);
            all.push(dst);
        }
        all
    }

    fn digest(values: &[Vec<f32>]) -> u64 {
        values
            .iter()
            .flatten()
            .fold(0xcbf2_9ce4_8422_2325, |h, v| (h ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3))
    }

    #[test]
    fn the_shapes_gemm_sums_across_lanes_are_recognized() {
        let routes: Vec<Option<Route>> = SHAPES
            .iter()
            .map(|&(m, n, k)| {
                let (a, b) = (vec![0.0; m * k], vec![0.0; k * n]);
                route(View::new(&a, m, k), View::new(&b, n, k).t())
            })
            .collect();
        assert!(routes[..5].iter().all(|r| *r == Some(Route::Horizontal)), "{routes:?}");
        assert!(routes[5..].iter().all(|r| *r == Some(Route::RowMajorGemv)), "{routes:?}");
        // Outer-product layouts, and column vectors gemm reads down their columns, are not.
        let (a, b) = (vec![0.0; 256 * 256], vec![0.0; 256 * 256]);
        assert_eq!(route(View::new(&a, 256, 256), View::new(&b, 256, 256)), None);
        assert_eq!(route(View::new(&a, 4, 4), View::new(&b, 4, 4)), None);
        assert_eq!(route(View::new(&a, 256, 256).t(), View::new(&b, 256, 1)), None);
    }

    /// On a CPU whose widest vectors are AVX2's, `gemm` itself takes these paths: the module's
    /// sums are its sums, bit for bit.
    #[test]
    fn the_lane_order_is_gemms_own_on_avx2() {
        let avx2_only = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && !std::arch::is_x86_feature_detected!("avx512f");
        if !avx2_only {
            eprintln!("gemm runs 16-lane kernels here: the committed digest stands for its AVX2 sums");
            return;
        }
        let ours = products(product);
        let gemms = products(gemm_call);
        for (s, (ours, gemms)) in ours.iter().zip(&gemms).enumerate() {
            let same = ours.iter().zip(gemms).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same,
                "shape {:?} ({}): the sums differ from gemm's",
                SHAPES[s / 2],
                if s % 2 == 0 { "fresh" } else { "accumulated" }
            );
        }
    }

    /// The bits of these products on every CPU: `gemm`'s AVX2 sums, recorded on an AMD EPYC
    /// (Zen 3, AVX2 + FMA) by the test above's `gemm` calls.
    #[test]
    fn the_lane_reduced_products_have_the_same_bits_on_every_cpu() {
        assert_eq!(digest(&products(product)), EXPECTED_DIGEST);
    }

    const EXPECTED_DIGEST: u64 = 17_822_590_386_885_881_715;
}

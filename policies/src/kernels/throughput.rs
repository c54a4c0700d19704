//! Short calibration loops that measure what a core's arithmetic units sustain: independent
//! chains of f32 fused multiply-adds (AVX-512, AVX2 or scalar, the widest the CPU has) and of
//! `VDPBF16PS` where the CPU has it. Each returns the operations it did (two per multiply-add)
//! and a value that depends on every chain, so the loop cannot be left out.
#![allow(unsafe_code)]

/// Independent accumulators in flight: more than the FMA units × their latency of the CPUs seen
/// (2 × 4 on Zen 3, Zen 5 and Sapphire Rapids), so the loop is bound by throughput.
const CHAINS: usize = 16;

/// Runs `iterations` rounds of f32 fused multiply-adds on every chain; returns (flops, value).
pub(crate) fn f32_fma(iterations: u64) -> (u64, f32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F.
            return unsafe { x86::f32_avx512(iterations) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA.
            return unsafe { x86::f32_avx2(iterations) };
        }
    }
    let mut acc = [1.0f32; CHAINS];
    for _ in 0..iterations {
        for a in &mut acc {
            *a = std::hint::black_box(*a).mul_add(0.999_999, 1e-7);
        }
    }
    (2 * CHAINS as u64 * iterations, acc.iter().sum())
}

/// Runs `iterations` rounds of `VDPBF16PS` on every chain; `None` without the instruction.
pub(crate) fn bf16_dot(iterations: u64) -> Option<(u64, f32)> {
    #[cfg(target_arch = "x86_64")]
    if super::bf16::has_instruction() {
        // SAFETY: the CPU has AVX-512F and AVX512-BF16.
        return Some(unsafe { x86::bf16_avx512(iterations) });
    }
    let _ = iterations;
    None
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::CHAINS;

    /// The sum of every lane of every chain.
    #[target_feature(enable = "avx512f")]
    fn total512(acc: &[__m512; CHAINS]) -> f32 {
        acc.iter().map(|a| _mm512_reduce_add_ps(*a)).sum()
    }

    /// # Safety
    /// The CPU has AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn f32_avx512(iterations: u64) -> (u64, f32) {
        let (x, y) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
        let mut acc = [_mm512_set1_ps(1.0); CHAINS];
        for _ in 0..iterations {
            for a in &mut acc {
                *a = _mm512_fmadd_ps(*a, x, y);
            }
        }
        (2 * 16 * CHAINS as u64 * iterations, total512(&acc))
    }

    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn f32_avx2(iterations: u64) -> (u64, f32) {
        // AVX2 has 16 registers: 12 chains and the two operands.
        let (x, y) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
        let mut acc = [_mm256_set1_ps(1.0); 12];
        for _ in 0..iterations {
            for a in &mut acc {
                *a = _mm256_fmadd_ps(*a, x, y);
            }
        }
        let mut lanes = [0.0f32; 8];
        let mut total = 0.0;
        for a in &acc {
            // SAFETY: `lanes` holds 8 f32.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), *a) };
            total += lanes.iter().sum::<f32>();
        }
        (2 * 8 * 12 * iterations, total)
    }

    /// # Safety
    /// The CPU has AVX-512F and AVX512-BF16.
    #[target_feature(enable = "avx512f,avx512bf16")]
    pub(super) unsafe fn bf16_avx512(iterations: u64) -> (u64, f32) {
        // Pairs of small bf16 values (2⁻⁸ each): the chains grow by 2⁻¹⁵ a step, far from
        // overflowing.
        let pair: __m512bh = unsafe { std::mem::transmute(_mm512_set1_epi32(0x3b80_3b80)) };
        let mut acc = [_mm512_setzero_ps(); CHAINS];
        for _ in 0..iterations {
            for a in &mut acc {
                *a = _mm512_dpbf16_ps(*a, pair, pair);
            }
        }
        // 32 multiply-adds a vector.
        (2 * 32 * CHAINS as u64 * iterations, total512(&acc))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loops_count_what_they_compute() {
        // 3 rounds of x ← 0.999999·x + 1e-7 from 1 on every lane of every chain.
        let (flops, value) = f32_fma(3);
        let one = (0..3).fold(1.0f32, |x, _| x.mul_add(0.999_999, 1e-7));
        let lanes = flops / 2 / 3;
        assert!(lanes == 16 * CHAINS as u64 || lanes == 8 * 12 || lanes == CHAINS as u64, "{lanes}");
        assert!(
            (value - one * lanes as f32).abs() < 1e-3 * lanes as f32,
            "{value} vs {}",
            one * lanes as f32
        );
        match bf16_dot(4) {
            // Each lane adds 2 × 2⁻¹⁶ a round.
            Some((flops, value)) => {
                assert_eq!(flops, 2 * 32 * CHAINS as u64 * 4);
                assert_eq!(value, (16 * CHAINS) as f32 * 4.0 * 2.0 * 2f32.powi(-16));
            }
            None => assert!(!super::super::bf16::has_instruction()),
        }
    }
}

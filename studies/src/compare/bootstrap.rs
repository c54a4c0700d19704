//! The bootstrap behind `fleet compare`'s intervals, exact where the resamples are few.
//!
//! A group of n runs has nⁿ equally likely resamples (n draws with replacement, in order). The IQM
//! and the probability of improvement depend only on which runs a resample holds and how often,
//! not on their order, so the nⁿ resamples fall into C(2n − 1, n) multisets, each as likely as
//! its multinomial count n! / ∏ cᵢ!: 10 for 3 runs (27 resamples), 126 for 5 (3,125). Where the
//! multisets of a group, or of a pair of groups, number at most [`EXACT_LIMIT`], every one is
//! weighed and the percentile interval is the exact bootstrap distribution's: the same for any
//! seed. Past it, [`DRAWS`] resamples are drawn from a seeded stream, and the output says so.
//!
//! Percentiles interpolate linearly between order statistics (numpy's default), over the nⁿ
//! resamples in the exact case as over the draws otherwise: the exact interval equals what
//! enumerating every ordered resample gives.

use rand::Rng;
use serde::Serialize;

use super::{Interval, iqm, probability_of_improvement};

/// Resamples drawn per interval when the exact distribution has too many atoms.
pub const DRAWS: usize = 10_000;

/// The most weighted multisets an interval is computed from exactly: a pair of groups of 6 runs
/// (462² = 213,444) is within it, one of 7 (1,716²) is not.
pub const EXACT_LIMIT: u64 = 250_000;

/// How an interval was computed, as `compare.json` records it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum Resampling {
    /// Every resample weighed: `resamples` equally likely ones (nⁿ per group, their product for a
    /// pair), through their distinct multisets.
    Exact {
        /// The ordered resamples the distribution is over.
        resamples: u64,
    },
    /// `resamples` resamples drawn from the stream of `seed`.
    Drawn {
        /// How many.
        resamples: usize,
        /// The seed of the draws.
        seed: u64,
    },
}

/// One multiset of a group's runs: how often each run is in it, and how many ordered resamples
/// it stands for.
#[derive(Clone, Debug)]
struct Multiset {
    values: Vec<f64>,
    counts: Vec<u32>,
    weight: u64,
}

/// C(2n − 1, n): the multisets of n runs drawn n times, or `None` past `u64`.
fn multisets_of(n: usize) -> Option<u64> {
    if n == 0 {
        return Some(1);
    }
    let (top, k) = (2 * n as u64 - 1, n as u64);
    let mut c: u64 = 1;
    for i in 0..k {
        // c · (top − i) / (i + 1) is C(top, i + 1), always an integer.
        c = c.checked_mul(top - i)? / (i + 1);
    }
    Some(c)
}

/// Whether a distribution over these groups' multisets is within [`EXACT_LIMIT`].
fn exact_fits(sizes: &[usize]) -> bool {
    sizes
        .iter()
        .try_fold(1u64, |atoms, &n| atoms.checked_mul(multisets_of(n)?))
        .is_some_and(|atoms| atoms <= EXACT_LIMIT)
}

/// Every multiset of `x`'s runs with its weight.
fn multisets(x: &[f64]) -> Vec<Multiset> {
    let n = x.len();
    let mut factorial = vec![1u64; n + 1];
    for i in 1..=n {
        factorial[i] = factorial[i - 1] * i as u64;
    }
    let mut out = Vec::new();
    let mut counts = vec![0u32; n];
    fn fill(
        i: usize,
        left: u32,
        counts: &mut Vec<u32>,
        x: &[f64],
        factorial: &[u64],
        out: &mut Vec<Multiset>,
    ) {
        if i + 1 == counts.len() {
            counts[i] = left;
            let weight = counts.iter().fold(factorial[x.len()], |w, &c| w / factorial[c as usize]);
            let values =
                counts.iter().zip(x).flat_map(|(&c, &v)| std::iter::repeat_n(v, c as usize)).collect();
            out.push(Multiset { values, counts: counts.clone(), weight });
            return;
        }
        for c in (0..=left).rev() {
            counts[i] = c;
            fill(i + 1, left - c, counts, x, factorial, out);
        }
    }
    fill(0, n as u32, &mut counts, x, &factorial, &mut out);
    out
}

/// The 2.5th and 97.5th percentiles of the distribution of `atoms` (value, weight), each value
/// repeated as often as its weight, interpolated linearly between order statistics.
fn weighted_interval(mut atoms: Vec<(f64, u64)>) -> Interval {
    atoms.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: u64 = atoms.iter().map(|a| a.1).sum();
    // The value of order statistic `i` (0-based) of the expanded list.
    let at = |i: u64| {
        let mut seen = 0;
        for &(v, w) in &atoms {
            seen += w;
            if i < seen {
                return v;
            }
        }
        atoms[atoms.len() - 1].0
    };
    let quantile = |q: f64| {
        let pos = q * (total - 1) as f64;
        let (i, frac) = (pos.floor() as u64, pos - pos.floor());
        let low = at(i);
        if i + 1 < total { low + frac * (at(i + 1) - low) } else { low }
    };
    Interval { lo: quantile(0.025), hi: quantile(0.975) }
}

/// The 2.5th and 97.5th percentiles of equally likely `values`.
pub(super) fn percentile_interval(values: Vec<f64>) -> Interval {
    weighted_interval(values.into_iter().map(|v| (v, 1)).collect())
}

fn resample(x: &[f64], rng: &mut impl Rng, out: &mut Vec<f64>) {
    out.clear();
    out.extend((0..x.len()).map(|_| x[rng.random_range(0..x.len())]));
}

/// Where the draws come from when an interval is not exact: a seeded stream per interval.
pub struct Draws<'a, R: Rng> {
    /// The seed, for the record.
    pub seed: u64,
    /// The stream.
    pub rng: &'a mut R,
    /// Resamples to draw.
    pub resamples: usize,
}

/// The 95% bootstrap interval of the IQM of `x`: exact when its multisets are few enough, else
/// from `draws`.
pub fn iqm_interval<R: Rng>(x: &[f64], draws: Draws<'_, R>) -> (Interval, Resampling) {
    if exact_fits(&[x.len()]) {
        let atoms = multisets(x).into_iter().map(|m| (iqm(&m.values), m.weight)).collect();
        let resamples = (x.len() as u64).pow(x.len() as u32);
        return (weighted_interval(atoms), Resampling::Exact { resamples });
    }
    let mut buffer = Vec::with_capacity(x.len());
    let values = (0..draws.resamples)
        .map(|_| {
            resample(x, draws.rng, &mut buffer);
            iqm(&buffer)
        })
        .collect();
    (percentile_interval(values), Resampling::Drawn { resamples: draws.resamples, seed: draws.seed })
}

/// The 95% bootstrap intervals of IQM(a) − IQM(b) and of the probability of improvement of `a`
/// over `b` ("better" is larger when `higher`), each group resampled on its own: exact when the
/// pairs of multisets are few enough, else from `draws`.
pub fn pair_intervals<R: Rng>(
    a: &[f64],
    b: &[f64],
    higher: bool,
    draws: Draws<'_, R>,
) -> (Interval, Interval, Resampling) {
    if exact_fits(&[a.len(), b.len()]) {
        let (ma, mb) = (multisets(a), multisets(b));
        // The score of run p of `a` against run q of `b`, so that a pair of multisets' probability
        // of improvement is a sum over counts (exact: every term is a multiple of ½).
        let score: Vec<Vec<f64>> = a
            .iter()
            .map(|&x| b.iter().map(|&y| probability_of_improvement(&[x], &[y], higher)).collect())
            .collect();
        let iqm_b: Vec<f64> = mb.iter().map(|m| iqm(&m.values)).collect();
        let mut differences = Vec::with_capacity(ma.len() * mb.len());
        let mut improvements = Vec::with_capacity(ma.len() * mb.len());
        let pairs = (a.len() * b.len()) as f64;
        for sa in &ma {
            let iqm_a = iqm(&sa.values);
            for (sb, iqm_b) in mb.iter().zip(&iqm_b) {
                let weight = sa.weight * sb.weight;
                differences.push((iqm_a - iqm_b, weight));
                let mut total = 0.0;
                for (p, &ca) in sa.counts.iter().enumerate() {
                    for (q, &cb) in sb.counts.iter().enumerate() {
                        total += f64::from(ca * cb) * score[p][q];
                    }
                }
                improvements.push((total / pairs, weight));
            }
        }
        let resamples = (a.len() as u64).pow(a.len() as u32) * (b.len() as u64).pow(b.len() as u32);
        return (
            weighted_interval(differences),
            weighted_interval(improvements),
            Resampling::Exact { resamples },
        );
    }
    let (mut ra, mut rb) = (Vec::with_capacity(a.len()), Vec::with_capacity(b.len()));
    let mut differences = Vec::with_capacity(draws.resamples);
    let mut improvements = Vec::with_capacity(draws.resamples);
    for _ in 0..draws.resamples {
        resample(a, draws.rng, &mut ra);
        resample(b, draws.rng, &mut rb);
        differences.push(iqm(&ra) - iqm(&rb));
        improvements.push(probability_of_improvement(&ra, &rb, higher));
    }
    let how = Resampling::Drawn { resamples: draws.resamples, seed: draws.seed };
    (percentile_interval(differences), percentile_interval(improvements), how)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every ordered resample of `x` (nⁿ index tuples).
    fn every_resample(x: &[f64]) -> Vec<Vec<f64>> {
        let n = x.len();
        (0..n.pow(n as u32))
            .map(|mut code| {
                (0..n)
                    .map(|_| {
                        let i = code % n;
                        code /= n;
                        x[i]
                    })
                    .collect()
            })
            .collect()
    }

    /// numpy's percentile over a plain list.
    fn numpy_interval(mut values: Vec<f64>) -> Interval {
        values.sort_by(f64::total_cmp);
        let q = |q: f64| {
            let pos = q * (values.len() - 1) as f64;
            let (i, frac) = (pos.floor() as usize, pos - pos.floor());
            if i + 1 < values.len() { values[i] + frac * (values[i + 1] - values[i]) } else { values[i] }
        };
        Interval { lo: q(0.025), hi: q(0.975) }
    }

    fn no_draws(rng: &mut fleet_framework::rng::FleetRng) -> Draws<'_, fleet_framework::rng::FleetRng> {
        Draws { seed: 0, rng, resamples: 0 }
    }

    #[test]
    fn multisets_are_counted_and_weighted_as_the_ordered_resamples_they_stand_for() {
        assert_eq!([1, 2, 3, 5, 6, 7].map(|n| multisets_of(n).expect("fits")), [1, 3, 10, 126, 462, 1716]);
        for n in 1..=6 {
            let x: Vec<f64> = (0..n).map(|i| i as f64).collect();
            let m = multisets(&x);
            assert_eq!(m.len() as u64, multisets_of(n).expect("fits"), "n = {n}");
            assert_eq!(m.iter().map(|m| m.weight).sum::<u64>(), (n as u64).pow(n as u32), "n = {n}");
            assert!(m.iter().all(|m| m.values.len() == n && m.counts.iter().sum::<u32>() == n as u32));
        }
        assert!(exact_fits(&[5, 5]) && exact_fits(&[6, 6]) && exact_fits(&[3, 8]));
        assert!(!exact_fits(&[7, 7]) && !exact_fits(&[11]) && exact_fits(&[10]));
    }

    #[test]
    fn a_three_seed_interval_is_the_enumeration_of_every_resample_whatever_the_seed() {
        let (a, b) = ([10.0, 12.0, 15.0], [4.0, 9.0, 31.0]);
        let (ra, rb) = (every_resample(&a), every_resample(&b));
        let enumerated = numpy_interval(ra.iter().map(|r| iqm(r)).collect());
        for seed in [1, 2] {
            let mut rng = fleet_framework::rng::stream(seed, "test");
            let (i, how) = iqm_interval(&a, no_draws(&mut rng));
            assert_eq!(i, enumerated);
            assert_eq!(how, Resampling::Exact { resamples: 27 });
        }
        // 27 × 27 pairs, in order, for the difference and the probability of improvement.
        let mut differences = Vec::new();
        let mut improvements = Vec::new();
        for x in &ra {
            for y in &rb {
                differences.push(iqm(x) - iqm(y));
                improvements.push(probability_of_improvement(x, y, false));
            }
        }
        let mut rng = fleet_framework::rng::stream(3, "test");
        let (d, p, how) = pair_intervals(&a, &b, false, no_draws(&mut rng));
        assert_eq!(d, numpy_interval(differences));
        assert_eq!(p, numpy_interval(improvements));
        assert_eq!(how, Resampling::Exact { resamples: 729 });
    }

    #[test]
    fn five_seeds_are_exact_and_the_first_size_past_the_limit_is_drawn_and_seeded() {
        let x = [1.0, 4.0, 9.0, 16.0, 40.0];
        let enumerated = numpy_interval(every_resample(&x).iter().map(|r| iqm(r)).collect());
        let mut rng = fleet_framework::rng::stream(1, "test");
        assert_eq!(iqm_interval(&x, no_draws(&mut rng)), (enumerated, Resampling::Exact { resamples: 3125 }));
        let y: Vec<f64> = (0..7).map(|i| f64::from(i * i)).collect();
        let draw = |seed| {
            let mut rng = fleet_framework::rng::stream(seed, "test");
            pair_intervals(&y, &y, true, Draws { seed, rng: &mut rng, resamples: DRAWS })
        };
        let (d, _, how) = draw(4);
        assert_eq!(how, Resampling::Drawn { resamples: DRAWS, seed: 4 });
        assert!(d.lo < 0.0 && 0.0 < d.hi, "{d:?}");
        assert_eq!(draw(4), draw(4), "seeded");
        assert_ne!(draw(4).0, draw(5).0, "drawn: another seed, other draws");
    }
}

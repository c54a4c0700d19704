//! How well a score predicts a yes-or-no outcome: ROC AUC, the Brier score and a reliability
//! diagram.

use serde::Serialize;

/// The area under the ROC curve of `score` for `label`: the probability that a random positive
/// scores above a random negative, ties counted half (the Mann–Whitney U over n₊ · n₋). `None`
/// without a positive or without a negative.
pub fn auc(samples: &[(f32, bool)]) -> Option<f64> {
    let positives = samples.iter().filter(|s| s.1).count();
    let negatives = samples.len() - positives;
    if positives == 0 || negatives == 0 {
        return None;
    }
    let mut sorted: Vec<(f32, bool)> = samples.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Sum of the positives' ranks (1-based), ties given their average rank.
    let mut rank_sum = 0.0;
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j < sorted.len() && sorted[j].0 == sorted[i].0 {
            j += 1;
        }
        let average = (i + 1 + j) as f64 / 2.0;
        rank_sum += average * sorted[i..j].iter().filter(|s| s.1).count() as f64;
        i = j;
    }
    let (p, n) = (positives as f64, negatives as f64);
    Some((rank_sum - p * (p + 1.0) / 2.0) / (p * n))
}

/// The mean of (p − y)² over the samples, `None` for none.
pub fn brier(samples: &[(f32, bool)]) -> Option<f64> {
    if samples.is_empty() {
        return None;
    }
    let sum: f64 = samples.iter().map(|&(p, y)| (f64::from(p) - f64::from(u8::from(y))).powi(2)).sum();
    Some(sum / samples.len() as f64)
}

/// One bin of a reliability diagram.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReliabilityBin {
    /// The bin's lower edge.
    pub from: f64,
    /// Its upper edge (the last bin includes it).
    pub to: f64,
    /// Samples whose score falls in it.
    pub samples: u64,
    /// Their mean score.
    pub mean_score: f64,
    /// The share of them whose outcome happened.
    pub observed: f64,
}

/// A reliability diagram of `samples` over `bins` equal-width bins of [0, 1] (scores outside
/// are clamped into the end bins); bins without samples are left out.
pub fn reliability(samples: &[(f32, bool)], bins: usize) -> Vec<ReliabilityBin> {
    let mut count = vec![0u64; bins];
    let mut score = vec![0.0f64; bins];
    let mut hits = vec![0u64; bins];
    for &(p, y) in samples {
        let b = ((f64::from(p).clamp(0.0, 1.0) * bins as f64) as usize).min(bins - 1);
        count[b] += 1;
        score[b] += f64::from(p);
        hits[b] += u64::from(y);
    }
    (0..bins)
        .filter(|&b| count[b] > 0)
        .map(|b| ReliabilityBin {
            from: b as f64 / bins as f64,
            to: (b + 1) as f64 / bins as f64,
            samples: count[b],
            mean_score: score[b] / count[b] as f64,
            observed: hits[b] as f64 / count[b] as f64,
        })
        .collect()
}

/// The outcome's rate over `bins` groups of equal count (by rank of the score, ties kept
/// together where they fall), for a score that is not a probability: each bin's score range,
/// mean score and observed rate.
pub fn by_quantile(samples: &[(f32, bool)], bins: usize) -> Vec<ReliabilityBin> {
    let mut sorted = samples.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = sorted.len();
    (0..bins)
        .filter_map(|b| {
            let part = &sorted[b * n / bins..(b + 1) * n / bins];
            let count = part.len();
            (count > 0).then(|| ReliabilityBin {
                from: f64::from(part[0].0),
                to: f64::from(part[count - 1].0),
                samples: count as u64,
                mean_score: part.iter().map(|p| f64::from(p.0)).sum::<f64>() / count as f64,
                observed: part.iter().filter(|p| p.1).count() as f64 / count as f64,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_counts_ordered_pairs_and_half_the_ties() {
        // Positives 0.9, 0.4; negatives 0.5, 0.1, 0.4. Pairs (p, n): 0.9 beats all three; 0.4
        // beats 0.1, ties 0.4, loses to 0.5: (3 + 1 + ½) / 6.
        let s = [(0.9, true), (0.4, true), (0.5, false), (0.1, false), (0.4, false)];
        assert!((auc(&s).expect("both") - 4.5 / 6.0).abs() < 1e-12);
        assert_eq!(auc(&[(0.2, true), (0.1, false)]), Some(1.0));
        assert_eq!(auc(&[(0.1, true), (0.2, false)]), Some(0.0));
        assert_eq!(auc(&[(0.3, true), (0.3, false), (0.3, true)]), Some(0.5), "a constant score");
        assert_eq!(auc(&[(0.3, true)]), None, "no negative");
    }

    #[test]
    fn brier_and_reliability_by_hand() {
        let s = [(1.0, true), (0.0, false), (0.5, true), (0.5, false), (0.95, false)];
        // 0 + 0 + ¼ + ¼ + 0.9025, over 5.
        assert!((brier(&s).expect("some") - 1.4025 / 5.0).abs() < 1e-6);
        assert_eq!(brier(&[]), None);
        let bins = reliability(&s, 10);
        assert_eq!(bins.iter().map(|b| b.samples).collect::<Vec<_>>(), [1, 2, 2]);
        assert_eq!((bins[0].from, bins[0].observed), (0.0, 0.0));
        assert_eq!((bins[1].from, bins[1].observed, bins[1].mean_score), (0.5, 0.5, 0.5));
        // 1.0 goes into the last bin, with 0.95.
        assert_eq!((bins[2].from, bins[2].to, bins[2].observed), (0.9, 1.0, 0.5));
        assert!((bins[2].mean_score - 0.975).abs() < 1e-6);
    }

    #[test]
    fn quantile_bins_hold_equal_counts_in_score_order() {
        let s = [(5.0, true), (1.0, false), (3.0, true), (2.0, false), (4.0, false), (6.0, true)];
        let bins = by_quantile(&s, 3);
        let view: Vec<(f64, f64, u64, f64)> =
            bins.iter().map(|b| (b.from, b.to, b.samples, b.observed)).collect();
        assert_eq!(view, [(1.0, 2.0, 2, 0.0), (3.0, 4.0, 2, 0.5), (5.0, 6.0, 2, 1.0)]);
        assert!(by_quantile(&[], 10).is_empty());
    }
}

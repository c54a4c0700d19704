use super::*;
use crate::aggregate::{COUNT, RunSeries};

#[test]
fn the_interquartile_mean_trims_a_quarter_from_each_end() {
    assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]), 4.5, "mean of 3, 4, 5, 6");
    assert_eq!(iqm(&[100.0, 1.0, 2.0, 3.0, 4.0]), 3.0, "one trimmed from each end of five");
    assert!((iqm(&[1.0, 2.0, 100.0]) - 103.0 / 3.0).abs() < 1e-12, "fewer than four: the mean");
}

#[test]
fn the_probability_of_improvement_counts_pairs_and_half_the_ties() {
    let (a, b) = ([1.0, 2.0, 3.0], [2.0, 2.0, 5.0]);
    // Of the nine pairs, 3 > 2 twice and 2 = 2 twice: (2 + 2 × ½) / 9.
    assert!((probability_of_improvement(&a, &b, true) - 1.0 / 3.0).abs() < 1e-12);
    // Lower is better: 1 beats 2, 2, 5; 2 ties 2 twice and beats 5; 3 beats 5.
    assert!((probability_of_improvement(&a, &b, false) - 2.0 / 3.0).abs() < 1e-12);
    assert_eq!(probability_of_improvement(&[5.0], &[5.0], true), 0.5);
}

/// The `q`-quantile of a distribution given by equally likely atoms: the smallest atom whose
/// cumulative share reaches `q`.
fn exact_quantile(atoms: &mut [f64], q: f64) -> f64 {
    atoms.sort_by(f64::total_cmp);
    let k = ((q * atoms.len() as f64).ceil() as usize).clamp(1, atoms.len());
    atoms[k - 1]
}

/// Every resample of `x` (n^n equally likely index tuples), through `f`.
fn every_resample(x: &[f64], f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    every_resample_sets(x).iter().map(|sample| f(sample)).collect()
}

#[test]
fn the_bootstrap_interval_of_the_iqm_is_that_of_every_resample() {
    // Five runs: 3,125 resamples, enumerated; the Monte Carlo interval must land between the
    // exact distribution's 1st and 4th, and 96th and 99th, percentiles.
    let x = [1.0, 4.0, 9.0, 16.0, 40.0];
    let mut exact = every_resample(&x, iqm);
    let (lo_range, hi_range) = (
        (exact_quantile(&mut exact, 0.01), exact_quantile(&mut exact, 0.04)),
        (exact_quantile(&mut exact, 0.96), exact_quantile(&mut exact, 0.99)),
    );
    let i = iqm_interval(&x, RESAMPLES, &mut fleet_framework::rng::stream(1, "test"));
    assert!(lo_range.0 <= i.lo && i.lo <= lo_range.1, "{i:?} against {lo_range:?}");
    assert!(hi_range.0 <= i.hi && i.hi <= hi_range.1, "{i:?} against {hi_range:?}");
    assert!(i.lo < iqm(&x) && iqm(&x) < i.hi);
    // Seeded: the same stream gives the same interval.
    assert_eq!(i, iqm_interval(&x, RESAMPLES, &mut fleet_framework::rng::stream(1, "test")));
}

#[test]
fn the_bootstrap_interval_of_a_difference_resamples_each_group_on_its_own() {
    let (a, b) = ([10.0, 12.0, 15.0], [4.0, 9.0, 11.0]);
    // 27 × 27 equally likely pairs of resamples.
    let (ra, rb) = (every_resample(&a, iqm), every_resample(&b, iqm));
    let mut exact: Vec<f64> = ra.iter().flat_map(|x| rb.iter().map(move |y| x - y)).collect();
    let lo_range = (exact_quantile(&mut exact, 0.01), exact_quantile(&mut exact, 0.04));
    let hi_range = (exact_quantile(&mut exact, 0.96), exact_quantile(&mut exact, 0.99));
    let (d, p) = pair_intervals(&a, &b, true, RESAMPLES, &mut fleet_framework::rng::stream(2, "test"));
    assert!(lo_range.0 <= d.lo && d.lo <= lo_range.1, "{d:?} against {lo_range:?}");
    assert!(hi_range.0 <= d.hi && d.hi <= hi_range.1, "{d:?} against {hi_range:?}");
    // The probability of improvement's interval, likewise.
    let (pa, pb) = (every_resample_sets(&a), every_resample_sets(&b));
    let mut exact: Vec<f64> =
        pa.iter().flat_map(|x| pb.iter().map(move |y| probability_of_improvement(x, y, true))).collect();
    let lo_range = (exact_quantile(&mut exact, 0.01), exact_quantile(&mut exact, 0.04));
    let hi_range = (exact_quantile(&mut exact, 0.96), exact_quantile(&mut exact, 0.99));
    assert!(lo_range.0 <= p.lo && p.lo <= lo_range.1, "{p:?} against {lo_range:?}");
    assert!(hi_range.0 <= p.hi && p.hi <= hi_range.1, "{p:?} against {hi_range:?}");
}

fn every_resample_sets(x: &[f64]) -> Vec<Vec<f64>> {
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

/// A group whose runs end with `metric` at these values, at t = 0 and 1.
fn group(label: &str, metric: &str, values: &[f64]) -> Group {
    let j = metric_index(metric).expect("a metric");
    let runs = values
        .iter()
        .map(|&v| {
            let mut first = [Some(0.0); COUNT];
            let mut last = [Some(0.0); COUNT];
            first[j] = Some(v / 2.0);
            last[j] = Some(v);
            RunSeries { t: vec![0, 1], rows: vec![first, last] }
        })
        .collect();
    Group { label: label.into(), runs, behavior_cloning: false }
}

fn claim(group: &str, metric: &str, side: Side, than: &[&str]) -> Claim {
    Claim {
        text: format!("{group} {side:?} on {metric}"),
        group: group.into(),
        metric: metric.into(),
        side,
        than: than.iter().map(|s| (*s).to_owned()).collect(),
    }
}

#[test]
fn claims_hold_do_not_hold_or_are_inconclusive_by_their_intervals() {
    let groups = [
        group("C.U.R.", "violations", &[10.0, 12.0, 11.0, 13.0, 9.0]),
        group("Random", "violations", &[40.0, 45.0, 38.0, 50.0, 42.0]),
        group("Ensemble", "violations", &[8.0, 15.0, 11.0, 14.0, 7.0]),
    ];
    let m = compare_metric(&groups, "violations", 1, 1, RESAMPLES).expect("compared");
    assert!(!m.higher_is_better);
    let read = |c: &Claim| read_claim(c, &m).expect("readable");
    // Far fewer than Random: every interval below 0.
    let fewer = read(&claim("C.U.R.", "violations", Side::Lower, &["Random"]));
    assert_eq!(fewer.verdict, Verdict::Holds, "{fewer:?}");
    assert!(fewer.against[0].difference_interval.hi < 0.0);
    assert_eq!(fewer.against[0].probability_of_improvement, 1.0, "every run of C.U.R. has fewer");
    // More than Random: wholly on the other side.
    let more = read(&claim("C.U.R.", "violations", Side::Higher, &["Random"]));
    assert_eq!(more.verdict, Verdict::DoesNotHold);
    // Against every other group: Ensemble's runs overlap C.U.R.'s.
    let every = read(&claim("C.U.R.", "violations", Side::Lower, &[]));
    assert_eq!(every.against.len(), 2);
    assert_eq!(every.verdict, Verdict::Inconclusive, "{every:?}");
    // An unknown group is named.
    let e =
        read_claim(&claim("C.U.R.", "violations", Side::Lower, &["Thrifty"]), &m).expect_err("no such group");
    assert!(e.message.contains("`Thrifty`") && e.message.contains("Ensemble"), "{e}");
    // The earlier timestep is there too; a later one is refused by name.
    assert!(compare_metric(&groups, "violations", 0, 1, RESAMPLES).is_ok());
    let e = compare_metric(&groups, "violations", 7, 1, RESAMPLES).expect_err("past the end");
    assert!(e.to_string().contains("t = 7") && e.to_string().contains("t = 1"), "{e}");
    assert!(compare_metric(&groups, "succeses", 1, 1, RESAMPLES).is_err());
}

#[test]
fn behavior_cloning_has_no_rohe_and_the_pair_reads_either_way() {
    let mut bc = group("Behavior Cloning", "rohe", &[1.0, 2.0]);
    bc.behavior_cloning = true;
    let groups = [group("C.U.R.", "rohe", &[5.0, 6.0, 7.0]), group("Random", "rohe", &[1.0, 2.0, 3.0]), bc];
    let m = compare_metric(&groups, "rohe", 1, 3, 2_000).expect("compared");
    assert_eq!(m.groups.iter().map(|g| g.group.as_str()).collect::<Vec<_>>(), ["C.U.R.", "Random"]);
    let (ab, ba) = (m.pair("C.U.R.", "Random").expect("pair"), m.pair("Random", "C.U.R.").expect("pair"));
    assert_eq!(ab.difference, -ba.difference);
    assert_eq!(ab.difference_interval.lo, -ba.difference_interval.hi);
    assert_eq!(ab.probability_of_improvement + ba.probability_of_improvement, 1.0);
}

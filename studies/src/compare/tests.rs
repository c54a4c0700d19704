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
fn a_drawn_interval_of_the_iqm_lies_where_the_exact_distributions_percentiles_are() {
    // Seven runs: past the exact limit for a pair, not for one group; the drawn interval of the
    // group's IQM must land between the exact distribution's 1st and 4th, and 96th and 99th,
    // percentiles (823,543 resamples, enumerated here).
    let x = [1.0, 4.0, 9.0, 16.0, 40.0, 41.0, 90.0];
    let mut exact = every_resample(&x, iqm);
    let (lo_range, hi_range) = (
        (exact_quantile(&mut exact, 0.01), exact_quantile(&mut exact, 0.04)),
        (exact_quantile(&mut exact, 0.96), exact_quantile(&mut exact, 0.99)),
    );
    let draw = |seed| {
        let mut rng = fleet_framework::rng::stream(seed, "test");
        let draws = bootstrap::Draws { seed, rng: &mut rng, resamples: DRAWS };
        let (a, b, how) = bootstrap::pair_intervals(&x, &[0.0; 7], true, draws);
        assert_eq!(how, Resampling::Drawn { resamples: DRAWS, seed });
        assert_eq!(b.lo, 1.0, "every run is above 0");
        (a, b)
    };
    let (i, _) = draw(1);
    assert!(lo_range.0 <= i.lo && i.lo <= lo_range.1, "{i:?} against {lo_range:?}");
    assert!(hi_range.0 <= i.hi && i.hi <= hi_range.1, "{i:?} against {hi_range:?}");
    assert_eq!(draw(1), draw(1), "seeded: the same stream gives the same interval");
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
    Group { label: label.into(), runs, behavior_cloning: false, success_unit: None }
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
    let m = compare_metric(&groups, "violations", 1, 1, DRAWS).expect("compared");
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
    assert!(compare_metric(&groups, "violations", 0, 1, DRAWS).is_ok());
    let e = compare_metric(&groups, "violations", 7, 1, DRAWS).expect_err("past the end");
    assert!(e.to_string().contains("t = 7") && e.to_string().contains("t = 1"), "{e}");
    assert!(compare_metric(&groups, "succeses", 1, 1, DRAWS).is_err());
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

#[test]
fn a_verdict_carries_its_runs_and_one_from_three_runs_a_group_says_it_is_weak() {
    let five = [
        group("C.U.R.", "violations", &[10.0, 12.0, 11.0, 13.0, 9.0]),
        group("Random", "violations", &[40.0, 45.0, 38.0, 50.0, 42.0]),
    ];
    let m = compare_metric(&five, "violations", 1, 1, DRAWS).expect("compared");
    let reading = read_claim(&claim("C.U.R.", "violations", Side::Lower, &[]), &m).expect("readable");
    assert_eq!(
        reading.runs,
        [GroupRuns { group: "C.U.R.".into(), runs: 5 }, GroupRuns { group: "Random".into(), runs: 5 }]
    );
    assert!(!reading.weak);
    assert!(matches!(m.pairs[0].bootstrap, Resampling::Exact { resamples: 9_765_625 }), "{:?}", m.pairs[0]);
    let text = markdown(std::slice::from_ref(&m), std::slice::from_ref(&reading));
    assert!(text.contains("| **holds** |") && text.contains("the exact bootstrap"), "{text}");
    // It says what the figures are, and that five runs are few; the claims table has a heading
    // and a row per group compared with, the figures of one metric in one format.
    for words in [
        "interquartile",
        "95% percentile bootstrap",
        "P(A better than B) is the chance",
        "Few runs: the smallest group has 5",
        "`hard_resets` counts",
        "## Claims",
    ] {
        assert!(text.contains(words), "{words}: {text}");
    }
    assert!(text.contains("| Random | −31.3 | [−37.0, −27.7] | 1.00 |"), "{text}");
    assert!(text.contains("| C.U.R. | 5 | 11.0 | 11.0 | [9.3, 12.7] |"), "{text}");

    let three = [
        group("C.U.R.", "violations", &[10.0, 12.0, 11.0]),
        group("Random", "violations", &[40.0, 45.0, 38.0, 50.0, 42.0]),
    ];
    let m = compare_metric(&three, "violations", 1, 1, DRAWS).expect("compared");
    let reading = read_claim(&claim("C.U.R.", "violations", Side::Lower, &[]), &m).expect("readable");
    assert!(reading.weak, "{reading:?}");
    let text = markdown(std::slice::from_ref(&m), std::slice::from_ref(&reading));
    assert!(text.contains("**holds** (weak: 3 runs)"), "{text}");
    let json = serde_json::json!({ "claims": [reading] });
    assert!(
        glance_cell(&json["claims"][0]).starts_with("holds, weak (3 runs)"),
        "{}",
        glance_cell(&json["claims"][0])
    );
}

#[test]
fn every_comparison_names_its_unit_and_successes_take_the_one_the_runs_recorded() {
    let with = |label: &str, unit: Option<&str>| Group {
        success_unit: unit.map(str::to_owned),
        ..group(label, "successes", &[1.0, 2.0, 3.0])
    };
    let same = [with("A", Some("completed tasks")), with("B", Some("completed tasks"))];
    let m = compare_metric(&same, "successes", 1, 1, DRAWS).expect("compared");
    assert_eq!(m.unit, "completed tasks");
    assert!(markdown(std::slice::from_ref(&m), &[]).contains("at t = 1 (completed tasks; higher is better)"));
    let mixed = [with("A", Some("completed tasks")), with("B", Some("credit points"))];
    assert_eq!(unit("successes", &mixed), "mixed: completed tasks / credit points");
    assert!(unit("successes", &[with("A", None)]).contains("not recorded"));
    assert_eq!(unit("violations", &same), "constraint violations");
    for metric in crate::aggregate::METRICS.iter().filter(|m| **m != "t") {
        assert_ne!(unit(metric, &same), *metric, "{metric} has a unit");
    }
}

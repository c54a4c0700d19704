//! The custom-sampler example: its strategy is the one choosing the schedules (they are its
//! pulled-forward serial schedules, not the paper's samples), the task gets shorter as the
//! confidence grows, and nothing overlaps.

#[path = "../examples/custom_sampler.rs"]
mod example;

#[test]
fn the_example_sampler_chooses_the_schedules() {
    let rounds = example::run_study("pull_forward");
    let paper = example::run_study("anytime");
    assert_eq!(rounds.len(), 30);
    assert!(rounds.iter().all(|r| r.overlaps == 0));
    let (first, last) = (&rounds[0], &rounds[rounds.len() - 1]);
    assert!(last.total_time < first.total_time, "{} → {}", first.total_time, last.total_time);
    // Its schedules: both robots at their fastest, the second started whole seconds (4 steps)
    // before the fastest serial schedule would start it (half the serial time).
    for record in [first, last] {
        let (schedule, _) = record.schedule.as_ref().expect("the first and last schedules are kept");
        assert_eq!(schedule.executions[0], schedule.executions[1]);
        let pulled = record.serial_time / 2.0 - schedule.offsets[1];
        assert!(pulled >= 0.0 && (pulled / 4.0 - (pulled / 4.0).round()).abs() < 1e-9, "{pulled}");
    }
    assert_ne!(
        rounds.iter().map(|r| r.total_time).collect::<Vec<_>>(),
        paper.iter().map(|r| r.total_time).collect::<Vec<_>>(),
        "not the paper's sampler"
    );
}

//! The real-time clock of a session with a person: control ticks at Δt_s of wall time (divided
//! by the protocol's `time_scale`), never skipped. Each tick's start is measured against its
//! deadline; a tick that starts late is counted and kept in the report, and one more than a
//! period late re-anchors the clock there (a slip: the robots do not then rush to catch up).
//! The first tick of a round chooses the schedule (planning, not control): its time is reported
//! apart and the clock re-anchors after it.

use std::time::{Duration, Instant};

use serde::Serialize;

/// Where the clock reads the time and how it waits (the machine's, or a test's).
pub trait TimeSource {
    /// Now.
    fn now(&mut self) -> Instant;
    /// Waits until `deadline`.
    fn sleep_until(&mut self, deadline: Instant);
}

/// The machine's clock.
pub struct WallClock;

impl TimeSource for WallClock {
    fn now(&mut self) -> Instant {
        Instant::now()
    }
    fn sleep_until(&mut self, deadline: Instant) {
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
    }
}

/// A tick that started late.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LateTick {
    /// Rounds finished before it.
    pub round: usize,
    /// Its tick in the round.
    pub tick: usize,
    /// How late it started (s).
    pub seconds: f64,
}

/// The clock's report, `clock.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ClockReport {
    /// The wall time of a tick (s).
    pub period_seconds: f64,
    /// A tick later than this is late (s): a tenth of the period.
    pub tolerance_seconds: f64,
    /// Control ticks run.
    pub ticks: usize,
    /// Ticks that started late.
    pub late_ticks: usize,
    /// Ticks more than a period late, after which the clock re-anchored.
    pub slips: usize,
    /// The latest start (s).
    pub max_late_seconds: f64,
    /// The mean lateness over all ticks (s).
    pub mean_late_seconds: f64,
    /// The 95th percentile of the lateness (s).
    pub p95_late_seconds: f64,
    /// Rounds planned (a schedule chosen).
    pub planning_ticks: usize,
    /// Wall time choosing schedules (s).
    pub planning_seconds: f64,
    /// The late ticks, the first 1,000.
    pub late: Vec<LateTick>,
    /// Times the session waited for the operator's page to be open again.
    pub pauses: usize,
    /// Wall time those waits took (s), not counted as lateness.
    pub paused_seconds: f64,
    /// Rounds replayed from an interrupted session's record before this clock ran (`--resume`):
    /// the report covers the rounds after them.
    pub replayed_rounds: usize,
}

/// The clock.
pub struct RealTimeClock<S: TimeSource = WallClock> {
    source: S,
    period: Duration,
    anchor: Option<Instant>,
    since_anchor: u32,
    lateness: Vec<f64>,
    report: ClockReport,
}

impl<S: TimeSource> RealTimeClock<S> {
    /// A clock of `period` per tick on `source`; it anchors at its first tick.
    pub fn new(period: Duration, source: S) -> Self {
        let report = ClockReport {
            period_seconds: period.as_secs_f64(),
            tolerance_seconds: period.as_secs_f64() / 10.0,
            ..ClockReport::default()
        };
        Self { source, period, anchor: None, since_anchor: 0, lateness: Vec::new(), report }
    }

    /// Before control tick `tick` of round `round`: waits for its deadline and measures how late
    /// it starts; returns the lateness when it is more than the tolerance.
    pub fn wait(&mut self, round: usize, tick: usize) -> Option<LateTick> {
        let now = self.source.now();
        let anchor = *self.anchor.get_or_insert(now);
        let deadline = anchor + self.period * self.since_anchor;
        self.source.sleep_until(deadline);
        let started = self.source.now();
        let late = started.saturating_duration_since(deadline).as_secs_f64();
        self.report.ticks += 1;
        self.lateness.push(late);
        self.since_anchor += 1;
        if late > self.period.as_secs_f64() {
            self.report.slips += 1;
            self.anchor = Some(started);
            self.since_anchor = 1;
        }
        (late > self.report.tolerance_seconds).then(|| {
            let tick = LateTick { round, tick, seconds: late };
            self.report.late_ticks += 1;
            self.report.max_late_seconds = self.report.max_late_seconds.max(late);
            if self.report.late.len() < 1000 {
                self.report.late.push(tick);
            }
            tick
        })
    }

    /// A planning tick took `seconds`: counted apart; the next control tick starts a new anchor.
    pub fn planned(&mut self, seconds: f64) {
        self.report.planning_ticks += 1;
        self.report.planning_seconds += seconds;
        self.anchor = None;
        self.since_anchor = 0;
    }

    /// The session waited `seconds` for the operator (a closed page): counted apart; the next
    /// control tick starts a new anchor, so the wait is no tick's lateness.
    pub fn paused(&mut self, seconds: f64) {
        self.report.pauses += 1;
        self.report.paused_seconds += seconds;
        self.anchor = None;
        self.since_anchor = 0;
    }

    /// The report so far.
    pub fn report(&self) -> ClockReport {
        let mut report = self.report.clone();
        let n = self.lateness.len();
        if n > 0 {
            report.mean_late_seconds = self.lateness.iter().sum::<f64>() / n as f64;
            let mut sorted = self.lateness.clone();
            sorted.sort_by(f64::total_cmp);
            report.p95_late_seconds = sorted[((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1];
        }
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A clock that only moves when told: `work` is what each tick's body takes.
    struct Fake {
        now: Instant,
        work: Vec<Duration>,
        slept: Vec<Duration>,
    }

    impl TimeSource for Fake {
        fn now(&mut self) -> Instant {
            self.now
        }
        fn sleep_until(&mut self, deadline: Instant) {
            if deadline > self.now {
                self.slept.push(deadline - self.now);
                self.now = deadline;
            }
        }
    }

    fn run(work: &[u64]) -> (ClockReport, Vec<Duration>) {
        let mut clock = RealTimeClock::new(
            Duration::from_millis(100),
            Fake { now: Instant::now(), work: Vec::new(), slept: Vec::new() },
        );
        for (tick, &ms) in work.iter().enumerate() {
            clock.wait(0, tick);
            clock.source.now += Duration::from_millis(ms);
            clock.source.work.push(Duration::from_millis(ms));
        }
        let slept = clock.source.slept.clone();
        (clock.report(), slept)
    }

    #[test]
    fn ticks_keep_to_the_period_and_a_late_one_is_reported_not_dropped() {
        // Ticks that take 20 ms: each waits the other 80 ms, none is late.
        let (report, slept) = run(&[20; 5]);
        assert_eq!((report.ticks, report.late_ticks, report.slips), (5, 0, 0));
        assert_eq!(slept, vec![Duration::from_millis(80); 4]);
        // A tick of 150 ms: the next starts 50 ms late (reported), the one after on time again.
        let (report, _) = run(&[20, 150, 20, 20]);
        assert_eq!((report.ticks, report.late_ticks, report.slips), (4, 1, 0));
        assert_eq!(report.late[0].tick, 2);
        assert!((report.late[0].seconds - 0.05).abs() < 1e-9);
        // A tick of 350 ms: the next starts 250 ms late, a slip; the clock re-anchors there, so
        // the tick after it waits its whole period rather than rushing.
        let (report, slept) = run(&[20, 350, 20, 20]);
        assert_eq!((report.late_ticks, report.slips), (1, 1));
        assert!((report.max_late_seconds - 0.25).abs() < 1e-9);
        assert_eq!(slept.last(), Some(&Duration::from_millis(80)));
        assert!(report.p95_late_seconds > 0.2 && report.mean_late_seconds > 0.0);
    }

    #[test]
    fn planning_is_counted_apart_and_restarts_the_clock() {
        let mut clock = RealTimeClock::new(
            Duration::from_millis(100),
            Fake { now: Instant::now(), work: vec![], slept: vec![] },
        );
        clock.wait(0, 1);
        clock.source.now += Duration::from_millis(700);
        clock.planned(0.7);
        assert_eq!(clock.wait(1, 1), None, "the tick after planning is not late");
        let report = clock.report();
        assert_eq!((report.planning_ticks, report.late_ticks), (1, 0));
        assert!((report.planning_seconds - 0.7).abs() < 1e-12);
    }
}

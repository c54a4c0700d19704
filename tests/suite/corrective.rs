//! The corrective plugin tick by tick: it reproduces the paper's batch loop for two robots, its
//! schedules survive an adversarial operator for N = 2, 3, 4 robots and M = 1, 2 operators (and a
//! deliberately unsound check does not), and the slow-transit scene alternates its passes.

use std::path::{Path, PathBuf};

use bevy_app::App;
use bevy_ecs::message::Messages;
use fleet_corrective::coordination::{Coordination, Team};
use fleet_corrective::sampler::{
    Anytime, NamedSampler, Problem, SamplerChoice, SamplerRegistration, Samplers, ScheduleSampler,
    Sequencing, alternating, choice,
};
use fleet_corrective::schedule::{
    Execution, Optimized, SamplingConfig, Schedule, ScheduleSource, sample_execution,
};
use fleet_corrective::study::{run_trial, run_trial_batch, run_trial_in};
use fleet_corrective::{
    ConfidenceState, Correction, CorrectivePlugin, Corrector, PairLog, RoundFinished, ScheduleChosen,
};
use fleet_framework::Named;
use fleet_framework::rng::FleetRng;
use fleet_schedule::{ResolvedSandingScene, SandingScene, learn, study};
use rand::Rng;

/// The reduced study of `tests/suite/schedule.rs`: the task at 4 Hz, 60 executions.
const SMALL: &str = "SandingScene(
    seed: 3,
    task: (sample_rate: 4.0),
    confidence: (mu_c: 0.15, gamma_c: 0.8),
    study: (trials: 1, executions: 60, sampling_iterations: 300),
)
";

fn scene(text: &str) -> SandingScene {
    fleet_framework::scene::parse(Path::new("test.ron"), text).expect("the test scene parses")
}

#[test]
fn the_tick_by_tick_plugin_reproduces_the_batch_loop_for_two_robots() {
    let s = scene(SMALL);
    let model = learn(&s, 0);
    let ticks = run_trial(s.trial(&model, 0), || {}).pairs;
    let batch = run_trial_batch(s.trial(&model, 0));
    assert_eq!(ticks.len(), batch.len());
    assert_eq!(ticks.len(), 30);
    for (k, (a, b)) in ticks.iter().zip(&batch).enumerate() {
        assert_eq!(a.total_time, b.total_time, "iteration {k}: schedule length");
        assert_eq!(a.source, b.source, "iteration {k}");
        assert_eq!(a.high_confidence_fraction, b.high_confidence_fraction, "iteration {k}");
        assert_eq!(
            (a.overlaps, a.corrections, a.executed_steps),
            (b.overlaps, b.corrections, b.executed_steps),
            "iteration {k}"
        );
        assert_eq!(a.serial_time, b.serial_time, "iteration {k}");
        assert_eq!(a.schedule, b.schedule, "iteration {k}: the kept schedules");
    }
    // The study learns: the schedules are not all the same.
    assert!(ticks.last().expect("rounds").total_time < ticks[0].total_time);
}

/// A sampler with a deliberately unsound check: the paper's random draws, kept when the
/// robots' low-confidence regions do not overlap *as scheduled* (at most M robots low at every
/// step, no worst case of corrections considered).
struct NominalOnly(SamplingConfig);

impl Named<Samplers> for NominalOnly {
    const NAME: &'static str = "nominal-only";
    type Config = ();
}

impl NamedSampler for NominalOnly {
    fn from_config((): &(), sampling: &SamplingConfig) -> Self {
        Self(*sampling)
    }
}

impl ScheduleSampler for NominalOnly {
    fn choose(&mut self, problem: &Problem<'_>, _: Option<&Schedule>, rng: &mut FleetRng) -> Optimized {
        let (m, conf, team) = (problem.model, problem.conf, problem.team);
        let mut best = problem.serial();
        let mut source = ScheduleSource::Serial;
        let mut g = Vec::new();
        for _ in 0..self.0.iterations {
            let executions: Vec<Execution> = (0..team.robots)
                .map(|_| {
                    sample_execution(m, conf, &self.0, rng, &mut g);
                    Execution::new(g.clone())
                })
                .collect();
            let mut offsets = vec![0.0];
            for i in 1..team.robots {
                let step = rng.random_range(0..=executions[i - 1].length().floor() as u64) as f64;
                offsets.push(offsets[i - 1] + step);
            }
            let candidate = Schedule { executions, offsets };
            if candidate.total_time() < best.total_time()
                && candidate.low_confidence_timeline(m, conf, team.operators).is_ok()
            {
                best = candidate;
                source = ScheduleSource::Sampled;
            }
        }
        Optimized { schedule: best, source, feasible_samples: 0 }
    }
}

/// Learns on the reduced study with the simulated operator, then lets the adversary correct
/// `rounds` rounds with the confidence frozen; the adversary's overlaps.
fn attacked(team: Team, sampler: SamplerChoice, rounds: usize) -> (usize, usize) {
    let robots = team.robots;
    let mut s = scene(SMALL);
    s.study.team = team;
    s.study.executions = 30 * robots;
    s.study.adversary_rounds = rounds;
    s.study.sampler = sampler;
    let model = learn(&s, 0);
    let result = run_trial_in(App::new(), s.trial(&model, 0), || {});
    let adversary: Vec<_> = result.pairs.iter().filter(|p| p.adversary).collect();
    assert_eq!(adversary.len(), rounds);
    let learned: usize = result.pairs.iter().filter(|p| !p.adversary).map(|p| p.overlaps).sum();
    (adversary.iter().map(|p| p.overlaps).sum(), learned)
}

#[test]
fn the_adversary_finds_no_overlap_in_checked_schedules() {
    for (robots, operators, switch_time) in
        [(2, 1, 0), (2, 2, 0), (3, 1, 0), (3, 2, 0), (4, 1, 0), (4, 2, 0), (3, 2, 8)]
    {
        let team = Team { robots, operators, switch_time, ..Team::default() };
        let sampler = if team.strategy() == Coordination::Paired {
            choice::<Anytime>(())
        } else {
            choice::<Sequencing>(())
        };
        let (overlaps, learned) = attacked(team, sampler, 40);
        assert_eq!((overlaps, learned), (0, 0), "N = {robots}, M = {operators}, switching {switch_time}");
    }
}

#[test]
fn the_adversary_breaks_schedules_of_an_unsound_check() {
    for (robots, operators) in [(2, 1), (3, 1)] {
        let (overlaps, _) =
            attacked(Team { robots, operators, ..Team::default() }, choice::<NominalOnly>(()), 40);
        assert!(overlaps > 0, "N = {robots}, M = {operators}: the adversary found nothing");
    }
}

fn slow_transit() -> SandingScene {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/sanding_slow_transit.ron"),
    )
    .expect("the slow-transit scene");
    let mut s = scene(&text);
    // The reduced study: 4 Hz, one trial of 60 executions.
    s.task.sample_rate = 4.0;
    s.confidence.mu_c = 0.15;
    s.confidence.gamma_c = 0.8;
    s.study.trials = 1;
    s.study.executions = 60;
    s.study.sampling_iterations = 300;
    s
}

#[test]
fn the_slow_transit_scene_converges_to_alternating_passes() {
    let passes = |s: &SandingScene| {
        let out = study(&ResolvedSandingScene { scene: s.clone(), path: PathBuf::from("t.ron") }, |_, _| {});
        let last = out.trials[0].pairs.last().expect("rounds").clone();
        let (schedule, conf) = last.schedule.clone().expect("the last schedule is kept");
        let problem = Problem { model: &out.model, conf: &conf, team: s.study.team };
        (last, problem.check(&schedule).is_some(), alternating(&problem).is_some())
    };
    let slow = slow_transit();
    let (last, feasible, handmade) = passes(&slow);
    assert!(feasible, "the final schedule is feasible");
    // Three variable strokes per robot, alternating: robot 1, 2, 1, 2, 1, 2 — five switches.
    assert_eq!(last.switches, 2 * slow.task.variable_passes - 1, "{last:?}");
    assert!(handmade, "a hand-built alternating schedule is feasible");
    // At the default transit speed the strokes cannot interleave.
    let mut fast = slow.clone();
    fast.task.transit_speed = 0.028;
    let (last, feasible, handmade) = passes(&fast);
    assert!(feasible);
    assert!(last.switches < 2 * fast.task.variable_passes - 1, "{last:?}");
    assert!(!handmade, "no alternating schedule is feasible with fast transits");
}

/// A person (or a real robot's interface) corrects from outside the app: with nobody pressing a
/// round has no correction; pressing on every robot at every tick corrects every tick at which
/// the operator is at a low-confidence robot, and the corrections reach the confidence. The
/// schedule chosen and the round finished go out as messages another part can read.
#[test]
fn corrections_come_in_from_outside_and_schedules_go_out() {
    let s = scene(SMALL);
    let model = learn(&s, 0);
    let mut app = App::new();
    app.add_plugins(CorrectivePlugin {
        model,
        task: s.task.clone(),
        confidence: s.confidence,
        sampling: s.study.sampling(),
        sampler: choice::<Anytime>(()),
        team: s.study.team,
        correction_rate: s.study.correction_rate,
        error_rate: s.study.error_rate,
        corrector: Corrector::External,
        seed: s.seed,
        trial: 0,
    });
    let mut chosen = app.world().resource::<Messages<ScheduleChosen>>().get_cursor();
    let mut finished = app.world().resource::<Messages<RoundFinished>>().get_cursor();
    let mut schedules = Vec::new();
    let mut rounds = Vec::new();
    let mut corrected = Vec::new();
    for pressing in [false, true] {
        loop {
            if pressing {
                for robot in 0..2 {
                    app.world_mut().write_message(Correction { robot, u: 1.0 });
                }
            }
            app.update();
            let world = app.world();
            schedules.extend(chosen.read(world.resource::<Messages<ScheduleChosen>>()).copied());
            let done: Vec<RoundFinished> =
                finished.read(world.resource::<Messages<RoundFinished>>()).copied().collect();
            if let Some(&f) = done.first() {
                rounds.push(f);
                corrected
                    .push(world.resource::<ConfidenceState>().observations.corrections.iter().sum::<u32>());
                break;
            }
        }
    }
    assert_eq!(schedules.iter().map(|c| c.round).collect::<Vec<_>>(), vec![0, 1]);
    assert_eq!(rounds.iter().map(|r| r.round).collect::<Vec<_>>(), vec![0, 1]);
    let log = &app.world().resource::<PairLog>().0;
    assert_eq!((rounds[0].corrections, log[0].corrections, corrected[0]), (0, 0, 0));
    let attended = log[1].executed_steps - log[1].operator_idle;
    assert!(attended > 0);
    assert_eq!(rounds[1].corrections, attended, "every attended low tick is corrected");
    assert!(corrected[1] > 0, "the corrections reach the observations");
    assert_eq!(rounds[1].overlaps, 0);
}

/// The study's driver runs `Update` alone and updates the message buffers itself: over a whole
/// trial they hold at most two ticks' messages (double buffering), not every message sent.
#[test]
fn the_drivers_message_buffers_stay_bounded() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    use bevy_app::Update;
    use bevy_ecs::prelude::*;
    use fleet_corrective::CorrectiveSystems;

    let s = scene(SMALL);
    let model = learn(&s, 0);
    let (most, sent) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
    let (m, n) = (most.clone(), sent.clone());
    let mut app = App::new();
    app.add_systems(
        Update,
        (move |corrections: Res<Messages<Correction>>, rounds: Res<Messages<RoundFinished>>| {
            m.fetch_max(corrections.len() + rounds.len(), Ordering::Relaxed);
            n.fetch_add(corrections.iter_current_update_messages().len(), Ordering::Relaxed);
        })
        .after(CorrectiveSystems::Observe),
    );
    let pairs = run_trial_in(app, s.trial(&model, 0), || {}).pairs;
    let corrections: usize = pairs.iter().map(|p| p.corrections).sum();
    assert!(corrections > 100, "the trial corrects: {corrections}");
    assert_eq!(sent.load(Ordering::Relaxed), corrections, "every correction is a message");
    let robots = s.study.team.robots;
    let most = most.load(Ordering::Relaxed);
    assert!(most <= 2 * (robots + 1), "{most} messages held at once of {corrections} sent");
}

/// A sampler that needs many samples: its own check refuses fewer.
struct ManySamples(SamplingConfig);

impl ScheduleSampler for ManySamples {
    fn choose(
        &mut self,
        problem: &Problem<'_>,
        incumbent: Option<&Schedule>,
        rng: &mut FleetRng,
    ) -> Optimized {
        fleet_corrective::sampler::Anytime(self.0).choose(problem, incumbent, rng)
    }
}

impl Named<Samplers> for ManySamples {
    const NAME: &'static str = "many";
    type Config = ();
    fn check((): &(), sampling: &SamplingConfig) -> Result<(), fleet_framework::ConfigError> {
        if sampling.iterations < 1000 {
            return Err(fleet_framework::ConfigError::new(
                "",
                "this sampler needs at least 1000 sampling_iterations",
            ));
        }
        Ok(())
    }
}

impl NamedSampler for ManySamples {
    fn from_config((): &(), sampling: &SamplingConfig) -> Self {
        Self(*sampling)
    }
}

#[test]
fn a_named_samplers_own_check_refuses_the_studys_settings_at_the_sampler() {
    let mut registry = fleet_driver::registry::builtin();
    registry.sampler::<ManySamples>();
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("many.ron");
    let text = SMALL.replace("study: (", "study: (sampler: \"many\", ");
    std::fs::write(&path, &text).expect("scene written");
    let refused =
        registry.scope(|| fleet_schedule::load(&path, &[]).expect_err("too few samples")).to_string();
    for part in ["many.ron:5:", "study.sampler", "at least 1000 sampling_iterations"] {
        assert!(refused.contains(part), "{part:?} not in {refused:?}");
    }
    let enough = ["study.sampling_iterations=1000".to_owned()];
    let resolved = registry.scope(|| fleet_schedule::load(&path, &enough)).expect("enough samples");
    assert_eq!(resolved.scene.study.sampler.name(), "many");
    assert!(resolved.scene.study.sampler.config::<ManySamples>().is_some());
    // Unregistered, the name is refused with the registered ones.
    let error = fleet_schedule::load(&path, &[]).expect_err("unknown").to_string();
    assert!(
        error.contains("many.ron:5:") && error.contains("`many`") && error.contains("anytime, sequencing"),
        "{error}"
    );
}

//! The fleet loop on a scripted environment and priority, against hand-computed traces of the
//! Fleet-DAgger rules: violations during teleop, resets, holds and the no-switch rule.

use std::collections::HashMap;

use bevy_app::{App, Update};
use bevy_ecs::prelude::*;
use fleet_framework::prelude::*;
use fleet_framework::{Env, FleetMetrics, Mode, RobotStates, Sup};

/// Robots that violate a constraint exactly when scripted: robot i entering a constraint state
/// during global step t if `(i, t)` is in `violations` and it moves then.
struct Scripted {
    robots: usize,
    violations: Vec<(usize, u64)>,
    in_constraint: Vec<bool>,
    t: u64,
}

impl Environment for Scripted {
    fn spaces(&self) -> Spaces {
        Spaces {
            observation_dims: 1,
            image: None,
            action: ActionSpace::Continuous { low: vec![-1.0], high: vec![1.0] },
        }
    }
    fn robots(&self) -> usize {
        self.robots
    }
    fn horizon(&self) -> u32 {
        1000
    }
    fn observe(&self, i: usize, observation: &mut [f32]) {
        observation[0] = i as f32;
    }
    fn constraint(&self, i: usize) -> bool {
        self.in_constraint[i]
    }
    fn step(&mut self, _actions: &Batch, moving: &[bool], _rng: &mut FleetRng, _moved: &mut [Moved]) {
        for &(i, t) in &self.violations {
            if t == self.t && moving[i] {
                self.in_constraint[i] = true;
            }
        }
        self.t += 1;
    }
    fn reset(&mut self, i: usize, _rng: &mut FleetRng) {
        self.in_constraint[i] = false;
    }
}

struct Zero;
impl Supervisor<Scripted> for Zero {
    fn act(&mut self, _: &Scripted, _: usize, _: &mut FleetRng, action: &mut [f32]) {
        action[0] = 0.0;
    }
}

struct Still;
impl Agent for Still {
    fn act(&mut self, _: &Batch, actions: &mut Batch) {
        actions.as_mut_slice().fill(0.0);
    }
    fn estimate(&mut self, _: &Batch, _: &Batch, _: &mut [RobotMetrics]) {}
}

/// Rankings by step; steps not listed rank nobody.
struct Script(HashMap<u64, Vec<usize>>);
impl PriorityFunction for Script {
    fn rank(&mut self, context: &PriorityContext<'_>, _: &mut FleetRng, ranking: &mut Vec<usize>) {
        ranking.extend(self.0.get(&context.t).into_iter().flatten());
    }
}

/// The scripted fleet with every plugin added, before `finish` and `cleanup`.
fn scripted(
    robots: usize,
    humans: usize,
    min_teleop: u32,
    hard_reset: u32,
    violations: &[(usize, u64)],
    ranks: &[(u64, &[usize])],
) -> App {
    let config = FleetConfig { robots, humans, min_teleop, hard_reset, steps: 100 };
    let mut app = App::new();
    app.add_plugins(FleetPlugin { strict_ambiguity: true, ..FleetPlugin::new(config, 1) });
    let env = Scripted { robots, violations: violations.to_vec(), in_constraint: vec![false; robots], t: 0 };
    app.add_plugins(EnvironmentPlugin::new(
        Env { env, rng: fleet_framework::rng::stream(1, "environment") },
        Sup::<Scripted> { supervisor: Box::new(Zero), rng: fleet_framework::rng::stream(1, "supervisor") },
    ))
    .add_plugins(AgentPlugin::new(Still))
    .add_plugins(PriorityPlugin::new(Script(ranks.iter().map(|(t, r)| (*t, r.to_vec())).collect())));
    app
}

/// `app`, finished as `fleet_driver::build_app` finishes its apps.
fn finished(mut app: App) -> App {
    app.finish();
    app.cleanup();
    app
}

/// Steps `steps` times and returns robot `i`'s (human, mode) per step.
fn follow(app: &mut App, i: usize, steps: u64) -> Vec<(Option<usize>, Mode)> {
    (0..steps)
        .map(|_| {
            app.update();
            let robots = app.world().resource::<RobotStates>();
            (robots.human[i], robots.mode[i])
        })
        .collect()
}

use Mode::*;

#[test]
fn a_violation_during_teleop_turns_into_a_reset_by_the_same_human_then_teleop_until_t_t() {
    // t_T = 6, t_R = 2: teleop from t = 0, violation during step 1, reset at t = 2, 3,
    // teleop again at 4, 5 (t_T not done), released at 6.
    let mut a = finished(scripted(3, 1, 6, 2, &[(0, 1)], &[(0, &[0])]));
    let got = follow(&mut a, 0, 8);
    let h = Some(0);
    assert_eq!(
        got,
        vec![
            (h, Teleop),
            (h, Teleop),
            (h, Reset),
            (h, Reset),
            (h, Teleop),
            (h, Teleop),
            (None, Robot),
            (None, Robot)
        ]
    );
    let m = a.world().resource::<FleetMetrics>();
    // Idle time counts the two reset steps (a constraint state); no step was spent waiting.
    assert_eq!(
        (m.violations, m.hard_resets, m.human_actions, m.switches, m.idle_time, m.waiting_time),
        (1, 1, 6, 2, 2, 0)
    );
}

#[test]
fn a_reset_after_a_short_teleop_holds_the_human_for_t_r_only_once_t_t_is_done() {
    // t_T = 2, t_R = 3: teleop t = 0, 1 (violation during 1), reset t = 2, 3, 4, free at 5.
    let mut a = finished(scripted(2, 1, 2, 3, &[(0, 1)], &[(0, &[0])]));
    let got = follow(&mut a, 0, 6);
    let h = Some(0);
    assert_eq!(got, vec![(h, Teleop), (h, Teleop), (h, Reset), (h, Reset), (h, Reset), (None, Robot)]);
}

#[test]
fn an_assignment_that_starts_with_a_reset_ignores_t_t() {
    // Robot 1 violates during step 0, idles at 1, is ranked at 2: reset at 2, 3 (t_R = 2), then
    // free although t_T = 10.
    let mut a = finished(scripted(2, 1, 10, 2, &[(1, 0)], &[(2, &[1])]));
    let got = follow(&mut a, 1, 6);
    let h = Some(0);
    assert_eq!(got, vec![(None, Robot), (None, Idle), (h, Reset), (h, Reset), (None, Robot), (None, Robot)]);
    let m = a.world().resource::<FleetMetrics>();
    // One step waiting, two being reset: all three in a constraint state.
    assert_eq!((m.idle_time, m.waiting_time, m.hard_resets), (3, 1, 1));
}

#[test]
fn a_robot_ranked_high_step_after_step_keeps_its_human() {
    let ranks: Vec<(u64, &[usize])> = (0..8).map(|t| (t, &[2usize, 0][..])).collect();
    let mut a = finished(scripted(3, 1, 1, 1, &[], &ranks));
    let got = follow(&mut a, 2, 8);
    assert!(got.iter().all(|g| *g == (Some(0), Teleop)), "{got:?}");
    assert_eq!(a.world().resource::<FleetMetrics>().switches, 1, "one assignment, no switch");
}

#[test]
fn a_human_whose_hold_ends_goes_to_the_new_top_robot() {
    // t_T = 2: robot 0 teleop at 0, 1; at 2 robot 1 ranks first and gets the human; robot 0,
    // ranked second with one human, loses it.
    let mut a = finished(scripted(3, 1, 2, 1, &[], &[(0, &[0]), (1, &[0]), (2, &[1, 0]), (3, &[1, 0])]));
    let r0 = follow(&mut a, 0, 4);
    assert_eq!(r0, vec![(Some(0), Teleop), (Some(0), Teleop), (None, Robot), (None, Robot)]);
}

#[test]
fn unordered_systems_on_the_same_data_fail_the_ambiguity_check() {
    // The real schedule passes (every test above builds it with strict_ambiguity); this one adds
    // two systems that write the ranking without an order, and must be refused.
    fn first(mut r: ResMut<fleet_framework::Ranking>) {
        r.0.clear();
    }
    fn second(mut r: ResMut<fleet_framework::Ranking>) {
        r.0.push(0);
    }
    let mut a = finished(scripted(2, 1, 1, 1, &[], &[]));
    a.add_systems(Update, (first, second).in_set(FleetSystems::Score));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| a.update()));
    assert!(result.is_err(), "an ambiguous schedule was accepted");
}

#[test]
fn startup_systems_run_once_before_the_first_step_and_update_once_per_step() {
    // `app.update()` runs `Update` directly, not bevy's `Main`; the startup schedules still run,
    // once, when the app is finished.
    #[derive(Resource, Default)]
    struct Runs {
        startup: u32,
        startup_seen_by_first_step: Option<u32>,
        steps: u32,
    }
    let mut a = scripted(2, 1, 1, 1, &[], &[]);
    a.init_resource::<Runs>();
    a.add_systems(bevy_app::Startup, |mut runs: ResMut<Runs>| runs.startup += 1);
    a.add_systems(Update, |mut runs: ResMut<Runs>| {
        let startup = runs.startup;
        runs.startup_seen_by_first_step.get_or_insert(startup);
        runs.steps += 1;
    });
    a.finish();
    a.cleanup();
    for _ in 0..3 {
        a.update();
    }
    let runs = a.world().resource::<Runs>();
    assert_eq!((runs.startup, runs.startup_seen_by_first_step, runs.steps), (1, Some(1), 3));
}

#[test]
fn an_environment_with_another_number_of_robots_than_the_fleet_is_refused() {
    let config = FleetConfig { robots: 2, humans: 1, min_teleop: 1, hard_reset: 1, steps: 10 };
    let mut a = App::new();
    a.add_plugins(FleetPlugin::new(config, 1));
    let env = Scripted { robots: 3, violations: Vec::new(), in_constraint: vec![false; 3], t: 0 };
    let plugin = EnvironmentPlugin::new(
        Env { env, rng: fleet_framework::rng::stream(1, "environment") },
        Sup::<Scripted> { supervisor: Box::new(Zero), rng: fleet_framework::rng::stream(1, "supervisor") },
    );
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        a.add_plugins(plugin);
    }));
    let message = result.expect_err("a 3-robot environment in a 2-robot fleet was accepted");
    let text = message.downcast_ref::<String>().map(String::as_str).unwrap_or_default();
    assert!(text.contains("the environment has 3 robots, the fleet 2"), "{text}");
}

//! The fleet as plain vectors: the same work as one `app.update()` on the navigation scene,
//! written as one function in the order of the system sets, with the scene's agent (the expert,
//! or the learner built and pretrained as the app builds it). Shared by the `overhead` and
//! `scaling` benches.

use std::path::Path;

use bevy_app::App;

use fleet_framework::prelude::*;
use fleet_framework::{
    AllocationPlan, Allocator, Assignment, FleetMetrics, HumanDataset, InterventionKind, Mode, PlanInput,
    StepOutcome, StepRecord, StepTransitions, StepView, rng,
};
use fleet_plugins::navigation::{Navigation, NavigationSupervisor};
use fleet_plugins::priority::CurPriority;

/// Past the warmup of C.U.R. (500 steps), where humans start helping.
pub const WARM_UP: usize = 1000;

pub fn scene(robots: usize, humans: usize) -> fleet_driver::ResolvedScene {
    // The fixed agent: this measures the loop, not the learner (see the policies benches).
    navigation(robots, humans, &["agent=Expert((noise: 0.5))"])
}

/// The navigation scene as written (the learner, pretrained), with online training or without.
pub fn learned_scene(training: bool) -> fleet_driver::ResolvedScene {
    navigation(100, 10, if training { &[] } else { &["agent.online_updates=false"] })
}

fn navigation(robots: usize, humans: usize, set: &[&str]) -> fleet_driver::ResolvedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let mut overrides = vec![
        format!("fleet.robots={robots}"),
        format!("fleet.humans={humans}"),
        "fleet.steps=1000000".into(),
    ];
    overrides.extend(set.iter().map(|s| s.to_string()));
    fleet_driver::scene::load(&path, &overrides).expect("valid scene")
}

pub fn app(resolved: &fleet_driver::ResolvedScene) -> App {
    fleet_driver::build_app(resolved, fleet_driver::AppOptions::default())
}

/// An intervention of the bare loop, kept in a slot per human.
#[derive(Clone, Copy, Debug)]
struct BareIntervention {
    robot: usize,
    started_as: InterventionKind,
    kind: InterventionKind,
    elapsed: u32,
}

/// The fleet as plain vectors, stepped by one function in the order of the system sets.
pub struct BareFleet {
    config: FleetConfig,
    env: Navigation,
    env_rng: FleetRng,
    supervisor: NavigationSupervisor,
    supervisor_rng: FleetRng,
    agent: Box<dyn Agent>,
    action_space: ActionSpace,
    priority: CurPriority,
    priority_rng: FleetRng,
    allocator: Allocator,
    plan: AllocationPlan,
    assignments: Vec<Assignment>,
    released: Vec<bool>,
    // Per robot.
    constraint: Vec<bool>,
    mode: Vec<Mode>,
    episode_step: Vec<u32>,
    reset_elapsed: Vec<u32>,
    reset_due: Vec<bool>,
    human: Vec<Option<usize>>,
    held: Vec<bool>,
    // Per human.
    interventions: Vec<Option<BareIntervention>>,
    observations: Batch,
    next_observations: Batch,
    proposed: Batch,
    executed: Batch,
    allocation_metrics: Vec<RobotMetrics>,
    ranking: Vec<usize>,
    moving: Vec<bool>,
    moved: Vec<Moved>,
    outcomes: Vec<StepOutcome>,
    transitions: StepTransitions,
    dataset: HumanDataset,
    metrics: FleetMetrics,
    record: FleetMetrics,
    t: u64,
}

impl BareFleet {
    /// The same parts the app builds for `resolved`, from the same generator streams.
    pub fn new(resolved: &fleet_driver::ResolvedScene) -> Self {
        let scene = &resolved.scene;
        let nav = scene.environment.config::<Navigation>().expect("a navigation scene");
        let map = nav.checked_map();
        let (n, m) = (scene.fleet.robots, scene.fleet.humans);
        let mut env_rng = rng::stream(scene.seed, "environment");
        let env = Navigation::new(map.clone(), nav.clone(), n, &mut env_rng);
        let supervisor = NavigationSupervisor::new(&map, nav.supervisor.clone());
        // The scene's agent, built (and a learner pretrained) exactly as the app builds it.
        let agent = fleet_driver::app::build_agent(resolved, n, true).expect("the scene's agent builds");
        let action_space = env.spaces().action;
        let cur = scene.allocation.config::<CurPriority>().expect("a C.U.R. allocation").clone();
        let (obs_dims, act_dims) = (env.spaces().observation_dims, action_space.dims());
        Self {
            config: scene.fleet.clone(),
            env,
            env_rng,
            supervisor,
            supervisor_rng: rng::stream(scene.seed, "supervisor"),
            agent,
            action_space,
            priority: CurPriority::new(cur).expect("a valid order"),
            priority_rng: rng::stream(scene.seed, "priority"),
            allocator: Allocator::default(),
            plan: AllocationPlan::default(),
            assignments: Vec::new(),
            released: vec![false; n],
            constraint: vec![false; n],
            mode: vec![Mode::Robot; n],
            episode_step: vec![0; n],
            reset_elapsed: vec![0; n],
            reset_due: vec![false; n],
            human: vec![None; n],
            held: vec![false; n],
            interventions: vec![None; m],
            observations: Batch::zeros(n, obs_dims),
            next_observations: Batch::zeros(n, obs_dims),
            proposed: Batch::zeros(n, act_dims),
            executed: Batch::zeros(n, act_dims),
            allocation_metrics: vec![RobotMetrics::default(); n],
            ranking: Vec::new(),
            moving: vec![false; n],
            moved: vec![Moved::default(); n],
            outcomes: vec![StepOutcome::default(); n],
            transitions: StepTransitions::default(),
            dataset: HumanDataset::default(),
            metrics: FleetMetrics::default(),
            record: FleetMetrics::default(),
            t: 0,
        }
    }

    /// One fleet step. The per-robot passes are written as the systems write theirs (iterating
    /// slices, the fields borrowed apart), so that the two sides differ in the framework alone,
    /// not in how tightly the compiler can compile a loop.
    pub fn step(&mut self) {
        let Self {
            config,
            env,
            env_rng,
            supervisor,
            supervisor_rng,
            agent,
            action_space,
            priority,
            priority_rng,
            allocator,
            plan,
            assignments,
            released,
            constraint,
            mode,
            episode_step,
            reset_elapsed,
            reset_due,
            human,
            held,
            interventions,
            observations,
            next_observations,
            proposed,
            executed,
            allocation_metrics,
            ranking,
            moving,
            moved,
            outcomes,
            transitions,
            dataset,
            metrics,
            record,
            t,
        } = self;
        let n = config.robots;
        let agent = agent.as_mut();

        // Observe.
        for (i, c) in constraint.iter_mut().enumerate() {
            env.observe(i, observations.row_mut(i));
            *c = env.constraint(i);
        }

        // Act.
        agent.act(observations, proposed);

        // Score: estimate, then rank.
        allocation_metrics.clear();
        allocation_metrics
            .extend(constraint.iter().map(|&constraint| RobotMetrics { constraint, ..Default::default() }));
        agent.estimate(observations, proposed, allocation_metrics);
        assignments.clear();
        held.clear();
        held.resize(n, false);
        for (h, iv) in interventions.iter().enumerate() {
            if let Some(iv) = iv {
                let a = Assignment {
                    human: h,
                    robot: iv.robot,
                    started_as: iv.started_as,
                    elapsed: iv.elapsed,
                    robot_in_constraint: constraint[iv.robot],
                    latency: 0,
                };
                held[iv.robot] = a.is_held(config.min_teleop);
                assignments.push(a);
            }
        }
        let context = PriorityContext {
            t: *t,
            metrics: allocation_metrics,
            human_of: human,
            held,
            humans: config.humans,
            reachable: &[],
        };
        ranking.clear();
        priority.rank(&context, priority_rng, ranking);

        // Allocate.
        let input = PlanInput {
            robots: config.robots,
            humans: config.humans,
            min_teleop: config.min_teleop,
            ranking,
            assignments,
            ..PlanInput::default()
        };
        allocator.plan(&input, plan);
        for &r in &plan.release {
            released[r] = true;
        }
        for a in assignments.iter() {
            if !released[a.robot] {
                continue;
            }
            released[a.robot] = false;
            interventions[a.human] = None;
            human[a.robot] = None;
            metrics.switches += 1;
        }
        for &(h, r) in &plan.assign {
            let kind = if constraint[r] { InterventionKind::HardReset } else { InterventionKind::Teleop };
            interventions[h] = Some(BareIntervention { robot: r, started_as: kind, kind, elapsed: 0 });
            human[r] = Some(h);
            metrics.switches += 1;
        }
        for ((m, h), &c) in mode.iter_mut().zip(human.iter()).zip(constraint.iter()) {
            *m = match (h.is_some(), c) {
                (true, true) => Mode::Reset,
                (true, false) => Mode::Teleop,
                (false, true) => Mode::Idle,
                (false, false) => Mode::Robot,
            };
        }

        // Intervene: hard resets count down, teleop replaces the action.
        for iv in interventions.iter_mut().flatten() {
            let r = iv.robot;
            if constraint[r] {
                iv.kind = InterventionKind::HardReset;
                reset_elapsed[r] += 1;
                reset_due[r] = reset_elapsed[r] >= config.hard_reset;
            } else {
                iv.kind = InterventionKind::Teleop;
            }
        }
        for (i, m) in mode.iter().enumerate() {
            let out = executed.row_mut(i);
            match m {
                Mode::Robot => out.copy_from_slice(proposed.row(i)),
                Mode::Teleop => supervisor.act(env, i, supervisor_rng, out),
                Mode::Reset | Mode::Idle => out.fill(0.0),
            }
            action_space.clip(out);
        }

        // Step: advance, then conclude.
        moving.clear();
        moving.extend(mode.iter().map(|m| m.moves()));
        moved.clear();
        moved.resize(n, Moved::default());
        env.step(executed, moving, env_rng, moved);
        let horizon = env.horizon();
        for i in 0..n {
            env.observe(i, next_observations.row_mut(i));
            let mut o = StepOutcome { moved: moving[i], ..StepOutcome::default() };
            if o.moved {
                o.success = moved[i].success;
                o.successes = moved[i].successes;
                o.reward = moved[i].reward;
                o.violated = env.constraint(i);
                o.soft_reset = !o.violated && (o.success || episode_step[i] + 1 >= horizon);
            }
            o.hard_reset = reset_due[i];
            if o.soft_reset || o.hard_reset {
                env.reset(i, env_rng);
            }
            outcomes[i] = o;
        }
        for (i, o) in outcomes.iter().enumerate() {
            metrics.successes += u64::from(o.successes);
            metrics.reward += o.reward;
            metrics.violations += u64::from(o.violated);
            metrics.idle_time += u64::from(matches!(mode[i], Mode::Idle | Mode::Reset));
            metrics.waiting_time += u64::from(mode[i] == Mode::Idle);
            metrics.human_actions += u64::from(human[i].is_some());
            if o.moved {
                episode_step[i] += 1;
            }
            if o.hard_reset {
                metrics.hard_resets += 1;
                reset_elapsed[i] = 0;
                reset_due[i] = false;
            }
            if o.soft_reset || o.hard_reset {
                episode_step[i] = 0;
            }
        }
        for iv in interventions.iter_mut().flatten() {
            iv.elapsed += 1;
        }

        // Aggregate.
        let tr = &mut *transitions;
        tr.robots.clear();
        tr.teleop.clear();
        tr.constraint.clear();
        tr.success.clear();
        tr.done.clear();
        dataset.observations.clear();
        dataset.actions.clear();
        for (i, (o, m)) in outcomes.iter().zip(mode.iter()).enumerate() {
            if !o.moved {
                continue;
            }
            let teleop = *m == Mode::Teleop;
            tr.robots.push(i);
            tr.teleop.push(teleop);
            tr.constraint.push(o.violated);
            tr.success.push(o.success);
            tr.done.push(o.violated || o.soft_reset);
            if teleop {
                dataset.observations.extend_from_slice(observations.row(i));
                dataset.actions.extend_from_slice(executed.row(i));
                dataset.len += 1;
            }
        }
        agent.observe_step(StepView { transitions, observations, actions: executed, next_observations });

        // Train, Record.
        agent.train(*t);
        record.clone_from(metrics);
        *t += 1;
    }
}

/// Runs the app and the bare loop side by side and panics at the first step where they differ.
pub fn check_same_work(resolved: &fleet_driver::ResolvedScene, steps: usize, every_rule: bool) {
    let mut app = app(resolved);
    let mut bare = BareFleet::new(resolved);
    step_side_by_side(&mut app, &mut bare, steps, every_rule);
}

/// Steps `app` and `bare` `steps` times side by side; panics at the first step where their
/// metrics differ, or if their datasets differ at the end. With `every_rule`, the steps must have
/// seen successes, hard resets, human actions and switches.
pub fn step_side_by_side(app: &mut App, bare: &mut BareFleet, steps: usize, every_rule: bool) {
    for t in 0..steps {
        app.update();
        bare.step();
        let record = app.world().resource::<StepRecord>();
        assert_eq!(record.metrics, bare.record, "the app and the bare loop differ at step {t}");
        assert_eq!(record.t, bare.t - 1);
    }
    let dataset = app.world().resource::<HumanDataset>();
    assert_eq!(dataset.len, bare.dataset.len, "the datasets differ");
    assert_eq!(dataset.observations, bare.dataset.observations, "the datasets differ");
    let m = &bare.record;
    // A check that only compares zeros would prove nothing.
    assert!(
        !every_rule || m.successes > 0 && m.hard_resets > 0 && m.human_actions > 0 && m.switches > 0,
        "the checked steps exercise every rule: {m:?}"
    );
}

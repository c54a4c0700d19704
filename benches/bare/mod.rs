//! The fleet as plain vectors: the same work as one `app.update()` on the navigation scene with
//! the expert agent, written as one function in the order of the system sets. Shared by the
//! `overhead` and `scaling` benches.

use std::path::Path;

use bevy_app::App;
use fleet::scene::{AgentConfig, EnvironmentConfig};
use fleet_framework::prelude::*;
use fleet_framework::{
    AllocationPlan, Allocator, Assignment, FleetMetrics, HumanDataset, InterventionKind, Mode, StepOutcome,
    StepRecord, StepTransitions, StepView, rng,
};
use fleet_plugins::navigation::{Navigation, NavigationSupervisor};
use fleet_plugins::priority::CurPriority;
use fleet_policies::fixed::ExpertAgent;

/// Past the warmup of C.U.R. (500 steps), where humans start helping.
pub const WARM_UP: usize = 1000;

pub fn scene(robots: usize, humans: usize) -> fleet::ResolvedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let overrides = vec![
        format!("fleet.robots={robots}"),
        format!("fleet.humans={humans}"),
        "fleet.steps=1000000".into(),
        // The fixed agent: this measures the loop, not the learner (see the policies benches).
        "agent=Expert((noise: 0.5))".into(),
    ];
    fleet::scene::load(&path, &overrides).expect("valid scene")
}

pub fn app(resolved: &fleet::ResolvedScene) -> App {
    fleet::build_app(resolved, fleet::AppOptions::default())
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
    agent: ExpertAgent,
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
    pub fn new(resolved: &fleet::ResolvedScene) -> Self {
        let scene = &resolved.scene;
        let EnvironmentConfig::Navigation(nav) = &scene.environment else {
            panic!("a navigation scene");
        };
        let scene_dir = resolved.path.parent().expect("the scene is in a folder");
        let (nav, map) = nav.resolve(scene_dir).expect("a valid navigation config");
        let (n, m) = (scene.fleet.robots, scene.fleet.humans);
        let mut env_rng = rng::stream(scene.seed, "environment");
        let env = Navigation::new(map.clone(), nav.clone(), n, &mut env_rng);
        let supervisor = NavigationSupervisor::new(&map, nav.supervisor.clone());
        let AgentConfig::Expert(agent_config) = &scene.agent else {
            panic!("the expert agent");
        };
        let expert = fleet::app::observation_expert(resolved).expect("navigation has an expert");
        let action_space = env.spaces().action;
        let agent = ExpertAgent::new(
            expert,
            action_space.clone(),
            agent_config.clone(),
            rng::stream(scene.seed, "agent"),
        );
        let cur = scene.allocation.cur_config().expect("a C.U.R. allocation");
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

    pub fn step(&mut self) {
        let n = self.config.robots;

        // Observe.
        for i in 0..n {
            self.env.observe(i, self.observations.row_mut(i));
            self.constraint[i] = self.env.constraint(i);
        }

        // Act.
        self.agent.act(&self.observations, &mut self.proposed);

        // Score: estimate, then rank.
        for i in 0..n {
            self.allocation_metrics[i] =
                RobotMetrics { constraint: self.constraint[i], ..Default::default() };
        }
        self.agent.estimate(&self.observations, &self.proposed, &mut self.allocation_metrics);
        self.assignments.clear();
        self.held.fill(false);
        for (h, iv) in self.interventions.iter().enumerate() {
            if let Some(iv) = iv {
                let a = Assignment {
                    human: h,
                    robot: iv.robot,
                    started_as: iv.started_as,
                    elapsed: iv.elapsed,
                    robot_in_constraint: self.constraint[iv.robot],
                };
                self.held[iv.robot] = a.is_held(self.config.min_teleop);
                self.assignments.push(a);
            }
        }
        let context = PriorityContext {
            t: self.t,
            metrics: &self.allocation_metrics,
            human_of: &self.human,
            held: &self.held,
            humans: self.config.humans,
        };
        self.ranking.clear();
        self.priority.rank(&context, &mut self.priority_rng, &mut self.ranking);

        // Allocate.
        let c = &self.config;
        self.allocator.plan(
            c.robots,
            c.humans,
            c.min_teleop,
            &self.ranking,
            &self.assignments,
            &mut self.plan,
        );
        for &r in &self.plan.release {
            self.released[r] = true;
        }
        for a in &self.assignments {
            if !self.released[a.robot] {
                continue;
            }
            self.released[a.robot] = false;
            self.interventions[a.human] = None;
            self.human[a.robot] = None;
            self.metrics.switches += 1;
        }
        for &(h, r) in &self.plan.assign {
            let kind =
                if self.constraint[r] { InterventionKind::HardReset } else { InterventionKind::Teleop };
            self.interventions[h] = Some(BareIntervention { robot: r, started_as: kind, kind, elapsed: 0 });
            self.human[r] = Some(h);
            self.metrics.switches += 1;
        }
        for i in 0..n {
            self.mode[i] = match (self.human[i].is_some(), self.constraint[i]) {
                (true, true) => Mode::Reset,
                (true, false) => Mode::Teleop,
                (false, true) => Mode::Idle,
                (false, false) => Mode::Robot,
            };
        }

        // Intervene: hard resets count down, teleop replaces the action.
        for iv in self.interventions.iter_mut().flatten() {
            let r = iv.robot;
            if self.constraint[r] {
                iv.kind = InterventionKind::HardReset;
                self.reset_elapsed[r] += 1;
                self.reset_due[r] = self.reset_elapsed[r] >= self.config.hard_reset;
            } else {
                iv.kind = InterventionKind::Teleop;
            }
        }
        for i in 0..n {
            let out = self.executed.row_mut(i);
            match self.mode[i] {
                Mode::Robot => out.copy_from_slice(self.proposed.row(i)),
                Mode::Teleop => self.supervisor.act(&self.env, i, &mut self.supervisor_rng, out),
                Mode::Reset | Mode::Idle => out.fill(0.0),
            }
            self.action_space.clip(out);
        }

        // Step: advance, then conclude.
        for i in 0..n {
            self.moving[i] = self.mode[i].moves();
            self.moved[i] = Moved::default();
        }
        self.env.step(&self.executed, &self.moving, &mut self.env_rng, &mut self.moved);
        let horizon = self.env.horizon();
        for i in 0..n {
            self.env.observe(i, self.next_observations.row_mut(i));
            let mut o = StepOutcome { moved: self.moving[i], ..StepOutcome::default() };
            if o.moved {
                o.success = self.moved[i].success;
                o.successes = self.moved[i].successes;
                o.reward = self.moved[i].reward;
                o.violated = self.env.constraint(i);
                o.soft_reset = !o.violated && (o.success || self.episode_step[i] + 1 >= horizon);
            }
            o.hard_reset = self.reset_due[i];
            if o.soft_reset || o.hard_reset {
                self.env.reset(i, &mut self.env_rng);
            }
            self.outcomes[i] = o;
        }
        for i in 0..n {
            let o = self.outcomes[i];
            let m = &mut self.metrics;
            m.successes += u64::from(o.successes);
            m.reward += o.reward;
            m.violations += u64::from(o.violated);
            m.idle_time += u64::from(self.mode[i] == Mode::Idle);
            m.human_actions += u64::from(self.human[i].is_some());
            if o.moved {
                self.episode_step[i] += 1;
            }
            if o.hard_reset {
                m.hard_resets += 1;
                self.reset_elapsed[i] = 0;
                self.reset_due[i] = false;
            }
            if o.soft_reset || o.hard_reset {
                self.episode_step[i] = 0;
            }
        }
        for iv in self.interventions.iter_mut().flatten() {
            iv.elapsed += 1;
        }

        // Aggregate.
        let tr = &mut self.transitions;
        tr.robots.clear();
        tr.teleop.clear();
        tr.constraint.clear();
        tr.success.clear();
        tr.done.clear();
        for i in 0..n {
            let o = self.outcomes[i];
            if !o.moved {
                continue;
            }
            let teleop = self.mode[i] == Mode::Teleop;
            tr.robots.push(i);
            tr.teleop.push(teleop);
            tr.constraint.push(o.violated);
            tr.success.push(o.success);
            tr.done.push(o.violated || o.soft_reset);
            if teleop {
                self.dataset.observations.extend_from_slice(self.observations.row(i));
                self.dataset.actions.extend_from_slice(self.executed.row(i));
                self.dataset.len += 1;
            }
        }
        self.agent.observe_step(StepView {
            transitions: &self.transitions,
            observations: &self.observations,
            actions: &self.executed,
            next_observations: &self.next_observations,
        });

        // Train, Record.
        self.agent.train(self.t);
        self.record.clone_from(&self.metrics);
        self.t += 1;
    }
}

/// Runs the app and the bare loop side by side and panics at the first step where they differ.
pub fn check_same_work(resolved: &fleet::ResolvedScene, steps: usize, every_rule: bool) {
    let mut app = app(resolved);
    let mut bare = BareFleet::new(resolved);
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

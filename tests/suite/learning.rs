//! The learned agent on navigation: pretraining, estimates, dataset aggregation, checkpoints and
//! determinism.

use std::path::Path;

use fleet_driver::eval::{EvalPolicy, evaluate};
use fleet_driver::run::{Progress, RunOptions};
use fleet_framework::prelude::*;
use fleet_framework::{AgentRes, Env, HumanDataset};
use fleet_plugins::navigation::Navigation;
use fleet_policies::LearnedAgent;

/// A learned navigation scene; `pretraining` is (demonstrations, policy steps, critic steps).
fn scene(dir: &Path, pretraining: (usize, usize, usize), extra: &str) -> fleet_driver::ResolvedScene {
    scene_sized(dir, pretraining, (64, 64, 4000), &format!(", members: 5{extra}"))
}

/// `size` is (hidden width, batch size, constraint transitions).
fn scene_sized(
    dir: &Path,
    pretraining: (usize, usize, usize),
    size: (usize, usize, usize),
    extra: &str,
) -> fleet_driver::ResolvedScene {
    let (demos, policy_steps, critic_steps) = pretraining;
    let (hidden, batch, constraint_data) = size;
    let text = format!(
        "Scene(seed: 11, fleet: (robots: 20, humans: 4, min_teleop: 3, hard_reset: 3, steps: 60),
           environment: Navigation(()),
           agent: Learned((hidden: [{hidden}, {hidden}], learning_rate: 0.001, batch_size: {batch},
             pretraining: (demonstrations: {demos}, policy_steps: {policy_steps},
                           constraint_data: {constraint_data}, critic_steps: {critic_steps}) {extra})),
           allocation: Random((threshold: 0.7)))"
    );
    let path = dir.join("learned.ron");
    std::fs::write(&path, text).expect("write scene");
    fleet_driver::scene::load(&path, &[]).expect("valid scene")
}

fn agent(app: &bevy_app::App) -> &LearnedAgent {
    &app.world().resource::<AgentRes<LearnedAgent>>().0
}

fn learned(resolved: &fleet_driver::ResolvedScene, pretrain: bool) -> Box<LearnedAgent> {
    Box::new(
        fleet_driver::app::build_agent_as::<LearnedAgent>(resolved, 1, pretrain).expect("a learned agent"),
    )
}

fn batch(rows: &[[f32; 2]]) -> Batch {
    let mut b = Batch::zeros(rows.len(), 2);
    for (i, r) in rows.iter().enumerate() {
        b.row_mut(i).copy_from_slice(r);
    }
    b
}

fn estimates(agent: &mut LearnedAgent, states: &[[f32; 2]]) -> (Batch, Vec<RobotMetrics>) {
    let obs = batch(states);
    let mut actions = Batch::zeros(states.len(), 2);
    agent.act(&obs, &mut actions);
    let mut metrics = vec![RobotMetrics::default(); states.len()];
    agent.estimate(&obs, &actions, &mut metrics);
    (actions, metrics)
}

/// Measured on this task: after 1,500 steps on 2,000 demonstrations the ensemble alone succeeds
/// in 60–90% of 50 episodes depending on the seed, an untrained one in none (its actions are
/// near zero or into a wall). 30% is well clear of both.
#[test]
fn pretraining_makes_the_ensemble_succeed_where_an_untrained_one_does_not() {
    let dir = tempfile::tempdir().expect("temp dir");
    let trained = evaluate(&scene(dir.path(), (2000, 1500, 0), ""), EvalPolicy::Agent, 50, None);
    let untrained = evaluate(&scene(dir.path(), (2000, 0, 0), ""), EvalPolicy::Agent, 50, None);
    assert!(trained.success_rate() >= 0.3, "trained: {trained:?}");
    assert!(untrained.success_rate() <= 0.05, "untrained: {untrained:?}");
}

#[test]
fn uncertainty_is_higher_off_the_demonstrations() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut agent = learned(&scene(dir.path(), (2000, 1500, 0), ""), true);
    // Demonstrated: the corridor down column 1 and along row 1. Never demonstrated: the free
    // corridor of row 9 and column 18.
    let demo_states = [[7.5, 60.0], [7.5, 40.0], [7.5, 20.0], [20.0, 7.5], [40.0, 7.5]];
    let far_states = [[60.0, 47.5], [75.0, 47.5], [92.5, 40.0], [92.5, 25.0], [85.0, 47.5]];
    let mean_u = |m: &[RobotMetrics]| m.iter().map(|m| m.uncertainty).sum::<f32>() / m.len() as f32;
    let (_, on) = estimates(&mut agent, &demo_states);
    let (_, off) = estimates(&mut agent, &far_states);
    assert!(mean_u(&off) > 2.0 * mean_u(&on), "uncertainty off {} vs on {}", mean_u(&off), mean_u(&on));
}

/// The corridors are 5 units wide in a 100 × 100 world: resolving them takes the paper's critic
/// size (256 × 256) and a few thousand updates; smaller or shorter, the critic stays flat.
#[test]
fn risk_is_higher_near_walls_after_critic_pretraining() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut agent =
        learned(&scene_sized(dir.path(), (500, 200, 2500), (256, 256, 10_000), ", members: 1"), true);
    // Risk of an action that heads for the left wall of column 1 (x ∈ [5, 10)): certain to
    // violate from 0.4 off the wall, safe from the corridor's middle.
    let risk = |agent: &mut LearnedAgent, states: &[[f32; 2]]| {
        let obs = batch(states);
        let towards_wall = batch(&vec![[-1.0, 0.0]; states.len()]);
        let mut metrics = vec![RobotMetrics::default(); states.len()];
        agent.estimate(&obs, &towards_wall, &mut metrics);
        metrics.iter().map(|m| m.risk).sum::<f32>() / states.len() as f32
    };
    let middle = risk(&mut agent, &[[7.5, 40.0], [7.5, 50.0], [7.5, 30.0]]);
    let edge = risk(&mut agent, &[[5.4, 40.0], [5.4, 50.0], [5.4, 30.0]]);
    assert!(edge > middle + 0.1, "risk near the wall {edge} vs middle {middle}");
}

#[test]
fn teleop_pairs_join_d_exactly_and_the_loss_on_d_falls() {
    let dir = tempfile::tempdir().expect("temp dir");
    let resolved = scene(dir.path(), (300, 20, 20), ", train_after: 0");
    let mut app = fleet_driver::build_app(&resolved, fleet_driver::AppOptions::default());
    let before = agent(&app).dataset_len();
    assert_eq!(before, 300);
    let loss_before = agent(&app).dataset_loss().expect("loss");
    let mut added = 0;
    for _ in 0..60 {
        app.update();
        // The framework keeps |D| and the step's pairs only: bounded by the fleet.
        let d = app.world().resource::<HumanDataset>();
        assert!(d.added() <= 20 && d.observations.len() == d.added() * 2, "{} pairs", d.added());
        added += d.added();
    }
    let teleop = app.world().resource::<HumanDataset>().len;
    assert_eq!(added, teleop, "each pair is the last step's once");
    assert!(teleop > 50, "the random allocation teleoperates: {teleop} pairs");
    assert_eq!(agent(&app).dataset_len(), before + teleop, "D grows by exactly the teleop transitions");
    assert_eq!(agent(&app).policy_updates(), 20 + 60);
    let loss_after = agent(&app).dataset_loss().expect("loss");
    assert!(loss_after < loss_before, "loss on D {loss_before} → {loss_after}");
    let _ = app.world().resource::<Env<Navigation>>();
}

#[test]
fn behavior_cloning_mode_does_not_train_online() {
    let dir = tempfile::tempdir().expect("temp dir");
    let resolved = scene(dir.path(), (300, 10, 10), ", online_updates: false");
    let mut app = fleet_driver::build_app(&resolved, fleet_driver::AppOptions::default());
    for _ in 0..20 {
        app.update();
    }
    assert_eq!(app.world().resource::<AgentRes<LearnedAgent>>().0.policy_updates(), 10);
}

#[test]
fn a_fleet_deployed_without_learning_keeps_its_pretrained_policy() {
    let dir = tempfile::tempdir().expect("temp dir");
    let resolved = scene(dir.path(), (300, 10, 10), ", train_after: 0");
    let run = |learning: bool| {
        let mut resolved = resolved.clone();
        resolved.scene.learning = learning;
        let mut app = fleet_driver::build_app(&resolved, fleet_driver::AppOptions::default());
        let states = [[7.5, 60.0], [30.0, 7.5], [60.0, 47.5]];
        let outputs = |app: &mut bevy_app::App| {
            estimates(&mut app.world_mut().resource_mut::<AgentRes<LearnedAgent>>().0, &states)
        };
        let before = outputs(&mut app);
        for _ in 0..30 {
            app.update();
        }
        let after = outputs(&mut app);
        let dataset = app.world().resource::<HumanDataset>().len;
        (agent(&app).policy_updates(), before == after, dataset)
    };
    // Learning: updates online. Deployed: the pretraining's 10 updates only, the same outputs after
    // 30 steps, and the humans' pairs still recorded.
    let (updates, unchanged, _) = run(true);
    assert!(updates > 10 && !unchanged, "{updates} updates");
    let (updates, unchanged, dataset) = run(false);
    assert_eq!(updates, 10);
    assert!(unchanged, "a deployed fleet's policy changed");
    assert!(dataset > 0);
}

#[test]
fn a_saved_agent_loads_to_identical_outputs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let resolved = scene(dir.path(), (500, 50, 50), "");
    let mut agent = learned(&resolved, true);
    let states = [[7.5, 60.0], [30.0, 7.5], [60.0, 47.5], [5.4, 33.0]];
    let (actions, metrics) = estimates(&mut agent, &states);
    agent.save_to(&dir.path().join("ckpt")).expect("save");

    let mut fresh = learned(&resolved, false);
    let (other, _) = estimates(&mut fresh, &states);
    assert_ne!(other, actions, "an unloaded agent differs");
    fresh.load_from(&dir.path().join("ckpt")).expect("load");
    let (loaded_actions, loaded_metrics) = estimates(&mut fresh, &states);
    assert_eq!(loaded_actions, actions);
    assert_eq!(loaded_metrics, metrics);
    assert_eq!(fresh.policy_updates(), agent.policy_updates());

    assert!(fresh.load_from(&dir.path().join("missing")).is_err());
}

#[test]
fn runs_with_learning_are_deterministic_and_save_checkpoints() {
    let dir = tempfile::tempdir().expect("temp dir");
    let resolved = scene(dir.path(), (300, 20, 20), ", train_after: 0");
    let run = |out: &str| {
        let options = RunOptions {
            out: Some(dir.path().join(out)),
            trace: true,
            progress: Progress::Quiet,
            ..Default::default()
        };
        fleet_driver::run::run(&resolved, &options).expect("run")
    };
    let first = run("a");
    run("b");
    for file in ["metrics.csv", "trace.jsonl"] {
        let read = |r: &str| std::fs::read(dir.path().join(r).join(file)).expect("output");
        assert_eq!(read("a"), read("b"), "{file} differs between identical learning runs");
    }
    assert!(first.training.policy_updates > 0);
    assert!(dir.path().join("a/checkpoints/final/policy.safetensors").is_file());
    let report = evaluate(
        &resolved,
        EvalPolicy::Agent,
        5,
        Some(fleet_driver::eval::load_agent(&resolved, &dir.path().join("a")).expect("load")),
    );
    assert_eq!(report.episodes, 5);
    assert!(report.successes + report.violations <= 5 && report.mean_return.is_finite(), "{report:?}");
    // What the checkpoint holds is the policy the run trained: the same in both identical runs,
    // and not the pretrained one it started from.
    let states = [[7.5, 60.0], [30.0, 7.5], [60.0, 47.5], [5.4, 33.0]];
    let loaded = |run: &str| {
        let mut agent = learned(&resolved, false);
        agent.load_from(&dir.path().join(run).join("checkpoints/final")).expect("load");
        estimates(&mut agent, &states)
    };
    let (trained, _) = loaded("a");
    assert_eq!(trained, loaded("b").0, "the two runs' checkpoints differ");
    let (pretrained, _) = estimates(&mut learned(&resolved, true), &states);
    assert_ne!(trained, pretrained, "the checkpoint holds the pretrained policy, not the trained one");
}

/// A learning run's outputs are byte-identical with one thread and two, in f32 and in bf16; the
/// two precisions differ.
#[test]
fn learning_runs_are_the_same_on_one_and_two_threads_in_either_precision() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut outputs = Vec::new();
    for precision in ["F32", "Bf16"] {
        let resolved = scene(dir.path(), (300, 20, 20), &format!(", train_after: 0, precision: {precision}"));
        let mut runs = Vec::new();
        for threads in [1, 2] {
            let out = dir.path().join(format!("{precision}-{threads}"));
            let options =
                RunOptions { out: Some(out.clone()), progress: Progress::Quiet, ..Default::default() };
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            pool.install(|| fleet_driver::run::run(&resolved, &options)).expect("run");
            let read = |file: &str| std::fs::read(out.join(file)).expect("an output");
            runs.push((read("metrics.csv"), read("checkpoints/final/policy.safetensors")));
        }
        assert!(runs[0] == runs[1], "{precision}: one thread and two differ");
        outputs.push(runs.swap_remove(0));
    }
    assert!(outputs[0].1 != outputs[1].1, "bf16 weights are not f32's");
}

/// `precision: Auto` runs in bf16 where the CPU has AVX512-BF16 and in f32 elsewhere, and
/// `summary.json` says which; its outputs are then those of the precision it chose.
#[test]
fn auto_precision_chooses_by_the_cpu_and_says_which() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut metrics = Vec::new();
    for precision in ["Auto", "F32", "Bf16"] {
        let resolved = scene(dir.path(), (300, 20, 20), &format!(", train_after: 0, precision: {precision}"));
        let out = dir.path().join(precision);
        let options = RunOptions { out: Some(out.clone()), progress: Progress::Quiet, ..Default::default() };
        fleet_driver::run::run(&resolved, &options).expect("run");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
                .expect("json");
        metrics.push((
            json["learner"]["precision"].as_str().map(str::to_owned),
            std::fs::read(out.join("metrics.csv")).expect("metrics"),
        ));
    }
    let chosen = if fleet_policies::bf16::instruction_agrees() { "Bf16" } else { "F32" };
    assert_eq!(metrics[0].0.as_deref(), Some(chosen));
    let same_as = if chosen == "Bf16" { &metrics[2] } else { &metrics[1] };
    assert!(metrics[0].1 == same_as.1, "Auto's outputs are {chosen}'s");
    assert!(metrics[1].1 != metrics[2].1, "the two precisions differ");
}

/// A learning run counts its products' arithmetic during the steps (not the pretraining), by
/// part, and reports it against the machine's peak in `summary.json` and the end-of-run table;
/// a run without a learner reports none.
#[test]
fn a_learning_run_reports_its_arithmetic_against_the_peak() {
    let dir = tempfile::tempdir().expect("temp dir");
    // 20 robots, 60 steps, 5 members of [64, 64] on 2 inputs and 2 outputs, batch 64, one
    // policy and one critic update a step (the gate open from the start), the safety critic.
    let resolved = scene(dir.path(), (300, 20, 20), ", train_after: 0");
    let options =
        RunOptions { out: Some(dir.path().join("a")), progress: Progress::Quiet, ..Default::default() };
    let summary = fleet_driver::run::run(&resolved, &options).expect("run");
    let learner = summary.learner.as_ref().expect("a learner's arithmetic");
    let w = learner.work;
    let (policy_macs, critic_macs) = (2 * 64 + 64 * 64 + 64 * 2, 4 * 64 + 64 * 64 + 64);
    let (steps, robots, batch) = (60u64, 20u64, 64u64);
    assert_eq!(summary.training.policy_updates, steps);
    assert_eq!(w.policy_forward, steps * 2 * 5 * batch * policy_macs);
    assert_eq!(w.policy_backward, steps * 2 * 5 * batch * (2 * policy_macs - 2 * 64));
    assert_eq!(w.policy_inference, steps * 2 * 5 * robots * policy_macs, "one inference a step, reused");
    assert_eq!(w.critic_forward, summary.training.critic_updates * 2 * 2 * batch * critic_macs);
    assert_eq!(
        w.critic_inference,
        steps * 2 * 2 * robots * critic_macs
            + summary.training.critic_updates * (2 * 5 * batch * policy_macs + 2 * 2 * batch * critic_macs),
        "risk estimates, and each update's next action and target values"
    );
    assert!(learner.agent_seconds > 0.0 && learner.agent_seconds <= summary.wall_seconds);
    let text = std::fs::read_to_string(dir.path().join("a/summary.json")).expect("summary");
    let json: serde_json::Value = serde_json::from_str(&text).expect("json");
    let gflop = json["learner"]["gflop"].as_f64().expect("gflop");
    assert!((gflop - w.product_flops() as f64 / 1e9).abs() < 1e-3, "{gflop}");
    assert_eq!(json["learner"]["flops"]["policy_forward"].as_u64(), Some(w.policy_forward));
    if let Some(peak) = &learner.peak {
        let share = json["learner"]["share_of_peak"].as_f64().expect("a share");
        let want = w.product_flops() as f64 / summary.wall_seconds / 1e9 / peak.gflops();
        assert!((share - want).abs() < 1e-3, "{share} vs {want}");
        assert!(fleet_driver::run::summary_table(&summary).contains("of the nominal f32 peak"));
    }
    // The share of the peak measured on this machine for the products' arithmetic (f32 here).
    assert_eq!(json["learner"]["precision"], "F32");
    assert!(json["learner"]["bf16_kernel"].is_null());
    let measured =
        fleet_policies::cpu::calibration().peak_gflops("F32", fleet_policies::cpu::learner_threads());
    assert_eq!(
        json["learner"]["measured_peak_gflop_per_s"].as_f64().map(|v| (v - measured).abs() < 1e-2),
        Some(true)
    );
    let share = json["learner"]["share_of_measured_peak"].as_f64().expect("a measured share");
    let want = w.product_flops() as f64 / summary.wall_seconds / 1e9 / measured;
    assert!((share - want).abs() < 1e-3, "{share} vs {want}");
    assert!(fleet_driver::run::summary_table(&summary).contains("GFLOP in f32 products"));
    assert!(fleet_driver::run::summary_table(&summary).contains("GFLOP/s measured here"));

    let path = dir.path().join("expert.ron");
    std::fs::write(
        &path,
        "Scene(seed: 11, fleet: (robots: 20, humans: 4, min_teleop: 3, hard_reset: 3, steps: 60),
           environment: Navigation(()), agent: Expert((noise: 0.5)), allocation: Random((threshold: 0.7)))",
    )
    .expect("write scene");
    let expert = fleet_driver::scene::load(&path, &[]).expect("valid scene");
    let options =
        RunOptions { out: Some(dir.path().join("b")), progress: Progress::Quiet, ..Default::default() };
    let summary = fleet_driver::run::run(&expert, &options).expect("run");
    assert!(summary.learner.is_none());
    let text = std::fs::read_to_string(dir.path().join("b/summary.json")).expect("summary");
    assert!(!text.contains("\"learner\""), "{text}");
}

/// The main job in miniature (`scenes/navigation.ron` with 40 robots, 6 humans, small networks
/// and 800 steps): the policy alone, evaluated before and after the run, improves from the
/// humans' teleoperation. Measured: 1% → 33% (seed 1) and 0% → 49% (seed 2) over 100 episodes.
#[test]
fn the_fleet_learns_from_its_humans() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let small = [
        "fleet.robots=40",
        "fleet.humans=6",
        "fleet.steps=800",
        "agent.hidden=[64,64]",
        "agent.batch_size=64",
        "agent.pretraining.demonstrations=500",
        "agent.pretraining.policy_steps=300",
        "agent.pretraining.critic_steps=300",
        "agent.pretraining.constraint_data=3000",
        "allocation.warmup=100",
        // A low û keeps the humans teleoperating uncertain robots, which is what this test is
        // about (the scene's paper threshold, 0.05, asks for help less at this small size).
        "allocation.uncertainty_threshold=0.002",
        "seed=1",
    ]
    .map(String::from);
    let resolved = fleet_driver::scene::load(&path, &small).expect("valid scene");
    let out = dir.path().join("run");
    let summary = fleet_driver::run::run(
        &resolved,
        &RunOptions { out: Some(out.clone()), trace: false, progress: Progress::Quiet, ..Default::default() },
    )
    .expect("run");
    assert!(summary.dataset > 500, "humans teleoperated: {} pairs", summary.dataset);

    let before = evaluate(&resolved, EvalPolicy::Agent, 100, None);
    let trained = fleet_driver::eval::load_agent(&resolved, &out).expect("checkpoint");
    let after = evaluate(&resolved, EvalPolicy::Agent, 100, Some(trained));
    assert!(
        after.success_rate() >= before.success_rate() + 0.2,
        "policy alone: {:.2} before, {:.2} after",
        before.success_rate(),
        after.success_rate()
    );

    let metrics = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics");
    let successes: Vec<u64> = metrics
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).expect("column").parse().expect("number"))
        .collect();
    let (first, last) = (successes[199], successes[799] - successes[599]);
    assert!(last > 3 * first.max(1), "successes in the first 200 steps {first}, in the last 200 {last}");
}

#[test]
fn the_cnn_classifier_learns_to_push_blocks_from_overhead_images() {
    // Measured: 0% success untrained, 80% after 200 steps (50 episodes of 30 pushes, seed 1).
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/block_push.ron");
    let load = |steps: usize| {
        let overrides = [
            format!("agent.pretraining.policy_steps={steps}"),
            "agent.pretraining.critic_steps=0".into(),
            "agent.pretraining.demonstrations=2000".into(),
            "agent.pretraining.constraint_data=100".into(),
            "agent.hidden=[128]".into(),
            "agent.batch_size=64".into(),
            "agent.learning_rate=0.001".into(),
            "environment.horizon=30".into(),
        ];
        fleet_driver::scene::load(&path, &overrides).expect("valid")
    };
    let trained = load(200);
    let agent =
        fleet_driver::app::build_agent_as::<LearnedAgent>(&trained, 1, true).expect("a learned agent");
    assert!(agent.is_convolutional(), "image observations are read by the CNN");
    let after = evaluate(&trained, EvalPolicy::Agent, 50, Some(Box::new(agent)));
    let before = evaluate(&load(0), EvalPolicy::Agent, 50, None);
    assert!(before.success_rate() <= 0.2, "untrained: {before:?}");
    assert!(after.success_rate() >= 0.5, "after pretraining: {after:?}");
}

#[test]
fn a_checkpoint_of_another_network_says_so_with_both_models() {
    let dir = tempfile::tempdir().expect("temp dir");
    let small = scene_sized(dir.path(), (200, 5, 5), (16, 32, 500), ", members: 2");
    let agent = learned(&small, true);
    agent.save_to(&dir.path().join("ckpt")).expect("save");
    let wide = scene_sized(dir.path(), (200, 5, 5), (32, 32, 500), ", members: 2");
    let mut other = learned(&wide, false);
    let error = other.load_from(&dir.path().join("ckpt")).expect_err("another network").to_string();
    assert!(error.contains("was made for another environment or network"), "{error}");
    assert!(error.contains("widths [16, 16]") && error.contains("widths [32, 32]"), "{error}");
    assert!(error.contains("2 observations and 2 continuous actions"), "{error}");
    // The same network loads.
    let mut same = learned(&small, false);
    same.load_from(&dir.path().join("ckpt")).expect("the same network");
}

/// A short run of the paper's learner (`tests/fixtures/learning/scene.ron`: pretraining, five
/// [256, 256] members, batch 512, the safety critic) gives, byte for byte, the outputs committed
/// beside it, on every CPU: the products' bits do not depend on the instruction set they run on
/// (AVX2 or AVX-512) nor on the version unless a change means to move them. After such a change,
/// write the fixture again with `fleet run tests/fixtures/learning/scene.ron --trace --out DIR`
/// and copy `metrics.csv`, `trace.jsonl`, `human_data.bin`, `scene.ron` (as `resolved.ron`) and
/// the checkpoint's digests (`sha256sum` in `DIR/checkpoints/final`) into the fixture.
#[test]
fn a_learning_run_gives_the_committed_bytes_on_any_cpu() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = crate::common::run_matches_fixture("learning", dir.path());
    checkpoint_matches_fixture("learning", &out);
}

/// The checkpoint of the run in `out` has the digests committed in `tests/fixtures/NAME`.
fn checkpoint_matches_fixture(name: &str, out: &Path) {
    use sha2::Digest;
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
    let isa = fleet_policies::cpu::kernel_isa(&fleet_policies::cpu::features());
    let digests = std::fs::read_to_string(fixture.join("checkpoint.sha256")).expect("fixture digests");
    for line in digests.lines() {
        let (digest, file) = line.split_once("  ").expect("`digest  file` lines");
        let bytes = std::fs::read(out.join("checkpoints/final").join(file)).expect("checkpoint file");
        let now = format!("{:x}", sha2::Sha256::digest(&bytes));
        let bf16 = fleet_policies::bf16::kernel().name();
        assert_eq!(
            now, digest,
            "{name}: checkpoints/final/{file} differs from the committed digest (kernels: {isa}, bf16: {bf16})"
        );
    }
}

/// The same learner with `precision: Bf16` (`tests/fixtures/learning-bf16/`, made with the
/// AVX512-BF16 instruction on an AMD EPYC, Zen 5) gives its committed bytes on every CPU: by
/// the instruction where the CPU has it, and by the emulation, here as well when it has (the
/// two kernels' sums are one order). Written again as `learning`'s fixture is, from
/// `tests/fixtures/learning-bf16/scene.ron`.
#[test]
fn a_bf16_learning_run_gives_the_committed_bytes_on_any_cpu_with_either_kernel() {
    use fleet_policies::bf16::{Bf16Kernel, instruction_agrees, kernel, set_kernel};
    let dir = tempfile::tempdir().expect("temp dir");
    let chosen = kernel();
    let out = crate::common::run_matches_fixture("learning-bf16", &dir.path().join(chosen.name()));
    checkpoint_matches_fixture("learning-bf16", &out);
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary");
    let json: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(json["learner"]["precision"], "Bf16");
    assert_eq!(json["learner"]["bf16_kernel"], chosen.name());
    if !instruction_agrees() {
        eprintln!(
            "this CPU has no AVX512-BF16 (or one that differs from the emulation): the run above was the emulation's; the instruction's kernel is left to a CPU with it"
        );
        return;
    }
    // The other kernel on this CPU (other tests of this process may compute bf16 products
    // meanwhile: their bits are the same with either).
    let other =
        if chosen == Bf16Kernel::Instruction { Bf16Kernel::Emulated } else { Bf16Kernel::Instruction };
    set_kernel(other).expect("this CPU has both");
    let out = crate::common::run_matches_fixture("learning-bf16", &dir.path().join(other.name()));
    checkpoint_matches_fixture("learning-bf16", &out);
    set_kernel(chosen).expect("as it was");
}

/// A small navigation scene whose safety critic learns from `source` (a `constraint_source`
/// value, or nothing for the environment's own data).
fn sourced(dir: &Path, name: &str, source: &str) -> fleet_driver::ResolvedScene {
    let source = if source.is_empty() {
        String::new()
    } else {
        format!(",\n                           constraint_source: {source}")
    };
    let text = format!(
        "Scene(seed: 11, fleet: (robots: 20, humans: 4, min_teleop: 3, hard_reset: 3, steps: 60),
           environment: Navigation(()),
           agent: Learned((members: 2, hidden: [32, 32], learning_rate: 0.001, batch_size: 64,
             pretraining: (demonstrations: 300, policy_steps: 50,
                           constraint_data: 2000, critic_steps: 50{source}))),
           allocation: Random((threshold: 0.7)))"
    );
    let path = dir.join(format!("{name}.ron"));
    std::fs::write(&path, text).expect("write scene");
    fleet_driver::scene::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"))
}

/// The safety critic's offline data come from the source the scene names: the environment's own
/// (navigation: random steps from starts spread over the map), the supervisor with noise, or the
/// pretrained policy with noise over whole episodes; each is the same again for the same seed, and
/// a wrong noise is refused at its field.
#[test]
fn the_critics_constraint_data_come_from_the_source_the_scene_names() {
    let dir = tempfile::tempdir().expect("temp dir");
    let states = [[0.1, 0.1], [0.5, -0.4], [-0.8, 0.9], [0.95, 0.95]];
    let mut seen = Vec::new();
    for (name, source) in
        [("own", ""), ("supervisor", "Supervisor((noise: 0.3))"), ("policy", "Policy((noise: 0.3))")]
    {
        let resolved = sourced(dir.path(), name, source);
        let mut a = learned(&resolved, true);
        let (transitions, violations) = a.safety_memory().expect("a safety critic");
        assert_eq!(transitions, 2000, "{name}: the data asked for");
        let risks: Vec<f32> = estimates(&mut a, &states).1.iter().map(|m| m.risk).collect();
        let mut again = learned(&resolved, true);
        assert_eq!(again.safety_memory(), Some((transitions, violations)), "{name}");
        assert_eq!(
            estimates(&mut again, &states).1.iter().map(|m| m.risk).collect::<Vec<_>>(),
            risks,
            "{name}: seeded"
        );
        seen.push((violations, risks));
    }
    for i in 0..seen.len() {
        for j in i + 1..seen.len() {
            assert_ne!(seen[i], seen[j], "sources {i} and {j} gave the critic the same data");
        }
    }
    let path = dir.path().join("bad.ron");
    let text = std::fs::read_to_string(dir.path().join("policy.ron"))
        .expect("scene")
        .replace("noise: 0.3", "noise: -0.5");
    std::fs::write(&path, text).expect("write");
    let e = fleet_driver::scene::load(&path, &[]).expect_err("a negative noise").to_string();
    assert!(
        e.contains("bad.ron:") && e.contains("pretraining.constraint_source") && e.contains("-0.5"),
        "{e}"
    );
}

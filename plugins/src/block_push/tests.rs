use std::num::NonZeroU32;

use super::*;
use fleet_framework::{NonNegative, Positive, rng};

fn env(robots: usize, config: BlockPushConfig) -> (BlockPush, FleetRng) {
    config.check().expect("valid config");
    let mut r = rng::stream(7, "test");
    (BlockPush::new(config, robots, &mut r), r)
}

fn push_once(e: &mut BlockPush, r: &mut FleetRng, moving: &[bool], action: usize) -> Vec<Moved> {
    let n = e.robots();
    let mut actions = Batch::zeros(n, 1);
    for i in 0..n {
        actions.row_mut(i)[0] = action as f32;
    }
    let mut moved = vec![Moved::default(); n];
    e.step(&actions, moving, r, &mut moved);
    moved
}

#[test]
fn a_cube_stays_without_a_push_and_moves_about_the_push_distance_with_one() {
    let (mut e, mut r) = env(2, BlockPushConfig::default());
    e.place(0, [0.0, 0.0], [0.3, 0.0]);
    e.place(1, [0.1, -0.1], [0.3, 0.0]);
    for _ in 0..5 {
        push_once(&mut e, &mut r, &[false, false], 0);
    }
    let still = e.cube(0);
    assert!(still[0].abs() < 1e-3 && still[1].abs() < 1e-3, "an unpushed cube rests: {still:?}");
    let moved = push_once(&mut e, &mut r, &[true, false], 0);
    let [x, z] = e.cube(0);
    let d = e.config().push_distance.get();
    assert!((x - d).abs() < 0.25 * d && z.abs() < 0.1 * d, "pushed +x by about {d}: {x}, {z}");
    assert_eq!(
        (moved[0].successes, moved[0].reward),
        (0, 1.0),
        "closer to the goal: credit 1, no completion"
    );
    let other = e.cube(1);
    assert!((other[0] - 0.1).abs() < 1e-3 && (other[1] + 0.1).abs() < 1e-3, "{other:?}");
    // Every direction moves the cube the way it says.
    for (k, dir) in PUSHES.iter().enumerate() {
        let before = e.cube(1);
        push_once(&mut e, &mut r, &[false, true], k);
        let after = e.cube(1);
        let along = (after[0] - before[0]) * dir[0] + (after[1] - before[1]) * dir[1];
        assert!((along - d).abs() < 0.25 * d, "push {k} moved {along}");
    }
}

#[test]
fn the_edge_band_is_a_constraint_and_reaching_the_goal_earns_five() {
    let (mut e, mut r) = env(1, BlockPushConfig::default());
    e.place(0, [0.38, 0.0], [0.0, 0.0]);
    assert!(!e.constraint(0));
    push_once(&mut e, &mut r, &[true], 0);
    assert!(e.constraint(0), "pushed into the band: {:?}", e.cube(0));
    e.place(0, [0.0, 0.0], [0.06, 0.0]);
    let moved = push_once(&mut e, &mut r, &[true], 0);
    assert_eq!(moved[0], Moved { success: true, successes: 1, reward: 5.0 }, "one completed task");
    // The 4-robot physical setup's rule: the credit is the success.
    let credit = BlockPushConfig { successes: BlockSuccesses::Credit, ..BlockPushConfig::default() };
    let (mut e, mut r) = env(1, credit);
    e.place(0, [0.0, 0.0], [0.06, 0.0]);
    assert_eq!(push_once(&mut e, &mut r, &[true], 0)[0], Moved { success: true, successes: 5, reward: 5.0 });
    e.place(0, [0.0, 0.0], [0.3, 0.0]);
    assert_eq!(push_once(&mut e, &mut r, &[true], 0)[0], Moved { success: false, successes: 1, reward: 1.0 });
}

fn supervisor_episodes(config: BlockPushConfig, random: bool) -> (usize, usize) {
    let (successes, _, episodes) = episodes_of(config, random, BlockPushSupervisor::for_table);
    (successes, episodes)
}

/// 50 episodes of the supervisor `make` builds (or of random pushes): successes, violations and
/// episodes.
fn episodes_of(
    config: BlockPushConfig,
    random: bool,
    make: impl Fn(&BlockPushConfig) -> BlockPushSupervisor,
) -> (usize, usize, usize) {
    let horizon = config.horizon.get();
    let (mut e, mut r) = env(50, config);
    let sup = make(e.config());
    let mut done = [false; 50];
    let mut successes = 0;
    let mut violations = 0;
    for _ in 0..horizon {
        let mut actions = Batch::zeros(50, 1);
        for i in 0..50 {
            actions.row_mut(i)[0] = if random {
                r.random_range(0..4) as f32
            } else {
                sup.choose(e.cube(i), e.goal(i), &mut r) as f32
            };
        }
        let moving: Vec<bool> = done.iter().map(|d| !d).collect();
        let mut moved = vec![Moved::default(); 50];
        e.step(&actions, &moving, &mut r, &mut moved);
        for i in 0..50 {
            if done[i] {
                continue;
            }
            if moved[i].success {
                successes += 1;
                done[i] = true;
            } else if e.constraint(i) {
                violations += 1;
                done[i] = true;
            }
        }
    }
    (successes, violations, 50)
}

fn keep_out_table() -> BlockPushConfig {
    BlockPushConfig {
        keep_out: NonNegative::of(0.2),
        start_region: NonNegative::of(0.36),
        goal_region: NonNegative::of(0.36),
        ..Default::default()
    }
}

#[test]
fn the_keep_out_disc_is_a_constraint_and_no_cube_or_goal_starts_in_it() {
    let (mut e, mut r) = env(200, keep_out_table());
    for i in 0..200 {
        let (cube, goal) = (e.cube(i), e.goal(i));
        for p in [cube, goal] {
            assert!((p[0] * p[0] + p[1] * p[1]).sqrt() >= 0.25 - 1e-6, "robot {i} starts at {p:?}");
        }
        assert!(!e.constraint(i));
    }
    e.place(0, [0.21, 0.0], [0.3, 0.3]);
    assert!(!e.constraint(0), "just outside the disc");
    push_once(&mut e, &mut r, &[true; 200], 1);
    assert!(e.constraint(0), "pushed into the disc: {:?}", e.cube(0));
}

#[test]
fn the_supervisor_pushes_around_the_keep_out_disc() {
    let config = BlockPushConfig { horizon: NonZeroU32::new(60).expect("positive"), ..keep_out_table() };
    let (successes, violations, episodes) =
        episodes_of(config.clone(), false, BlockPushSupervisor::for_table);
    assert!(successes >= 40 && violations <= 1, "{successes} goals, {violations} violations of {episodes}");
    // Heading straight for the goal, as without the disc, runs into it.
    let blind = |c: &BlockPushConfig| BlockPushSupervisor::new(c.supervisor.clone());
    let (_, straight, _) = episodes_of(config, false, blind);
    assert!(straight >= 8, "the straight way crosses the disc: {straight} violations");
}

#[test]
fn the_supervisor_reaches_the_goal_and_random_pushes_rarely_do() {
    let config = BlockPushConfig { horizon: NonZeroU32::new(20).expect("positive"), ..Default::default() };
    let (ok, n) = supervisor_episodes(config.clone(), false);
    assert!(ok >= 48, "supervisor: {ok} of {n}");
    let (ok, n) = supervisor_episodes(config, true);
    assert!(ok <= 15, "random: {ok} of {n}");
}

#[test]
fn the_environment_is_deterministic_and_resets_to_the_start_region() {
    let run = || {
        let (mut e, mut r) = env(4, BlockPushConfig::default());
        let mut trail = Vec::new();
        for k in 0..6 {
            push_once(&mut e, &mut r, &[true, true, k % 2 == 0, true], k % 4);
            trail.extend((0..4).flat_map(|i| e.cube(i)));
        }
        trail
    };
    assert_eq!(run(), run());
    let (mut e, mut r) = env(1, BlockPushConfig::default());
    for _ in 0..200 {
        e.reset(0, &mut r);
        let [x, z] = e.cube(0);
        assert!(x.abs() <= 0.15 + 1e-4 && z.abs() <= 0.15 + 1e-4 && !e.constraint(0));
        let [gx, gz] = e.goal(0);
        assert!(gx.abs() <= 0.3 && gz.abs() <= 0.3);
    }
}

#[test]
fn images_show_the_cube_and_the_goal_where_they_are() {
    let config = BlockPushConfig { observation: BlockObservation::Image(32), ..Default::default() };
    let (e, _) = env(1, config);
    let spaces = e.spaces();
    assert_eq!(spaces.image, Some(ImageShape { channels: 2, height: 32, width: 32 }));
    let mut img = vec![0.0; spaces.observation_dims];
    e.render([0.25, -0.25], [-0.2, 0.1], &mut img);
    let (cube, goal) = img.split_at(32 * 32);
    let area: f32 = cube.iter().sum::<f32>() * (1.0 / 32.0f32).powi(2);
    assert!((area - 0.05 * 0.05).abs() < 1e-5, "the cube's footprint: {area}");
    let centroid = |plane: &[f32]| {
        let total: f32 = plane.iter().sum();
        let (mut x, mut z) = (0.0, 0.0);
        for (k, v) in plane.iter().enumerate() {
            x += v * ((k % 32) as f32 + 0.5);
            z += v * ((k / 32) as f32 + 0.5);
        }
        [x / total / 32.0 - 0.5, z / total / 32.0 - 0.5]
    };
    let c = centroid(cube);
    let g = centroid(goal);
    assert!((c[0] - 0.25).abs() < 0.01 && (c[1] + 0.25).abs() < 0.01, "{c:?}");
    assert!((g[0] + 0.2).abs() < 0.02 && (g[1] - 0.1).abs() < 0.02, "{g:?}");
}

#[test]
fn images_of_a_table_with_walls_show_the_walls_in_a_third_plane() {
    let config = BlockPushConfig { observation: BlockObservation::Image(32), ..walled_table() };
    let (e, _) = env(1, config);
    let spaces = e.spaces();
    assert_eq!(spaces.image, Some(ImageShape { channels: 3, height: 32, width: 32 }));
    let mut img = vec![0.0; spaces.observation_dims];
    e.render([0.25, -0.25], [-0.2, 0.1], &mut img);
    let wall = &img[2 * 32 * 32..];
    let px = e.config().table.get() / 32.0;
    let area: f32 = wall.iter().sum::<f32>() * px * px;
    assert!((area - 0.6 * 0.03).abs() < 1e-5, "the wall's footprint: {area}");
    // Across the table's middle rows, and only there.
    for (k, v) in wall.iter().enumerate() {
        let z = -e.config().table.get() / 2.0 + ((k / 32) as f32 + 0.5) * px;
        let x = -e.config().table.get() / 2.0 + ((k % 32) as f32 + 0.5) * px;
        if *v > 0.0 {
            assert!(z.abs() < 0.015 + px && x.abs() < 0.3 + px, "wall drawn at {x}, {z}");
        }
    }
    let (cube, _) = img.split_at(32 * 32);
    assert!((cube.iter().sum::<f32>() * px * px - 0.05 * 0.05).abs() < 1e-5, "the cube as without walls");
}

#[test]
fn demonstrations_are_augmented_by_the_table_symmetries() {
    let (e, mut r) = env(1, BlockPushConfig::default());
    let demos = e.task_demos(200, &mut r);
    assert_eq!(demos.len(), 200);
    // The first eight copies of a demonstration are its rotations and mirror images: the same
    // distance to the goal, the push mapped along.
    let dist = |t: &Transition| {
        ((t.observation[0] - t.observation[2]).powi(2) + (t.observation[1] - t.observation[3]).powi(2)).sqrt()
    };
    for copy in &demos[1..8] {
        assert!((dist(copy) - dist(&demos[0])).abs() < 1e-5);
    }
    let distinct: std::collections::BTreeSet<u32> = demos[..8].iter().map(|t| t.action[0] as u32).collect();
    assert_eq!(distinct.len(), 4, "all four pushes appear among the symmetric copies");
    for t in &demos {
        let o = &t.observation;
        assert_eq!(t.action[0] as usize, push_toward([o[0], o[1]], [o[2], o[3]]), "{o:?}");
    }
    let data = e.constraint_data(300, &mut r);
    let violations = data.iter().filter(|t| t.constraint).count();
    assert!(violations > 10 && violations < 290, "constraint data has both labels: {violations}");
}

#[test]
fn bad_layouts_are_rejected_naming_the_field() {
    let refused = |text: &str| ron::from_str::<BlockPushConfig>(text).expect_err(text).to_string();
    assert!(refused("(cube_mass: -1.0)").contains("expected a finite number > 0, got -1"));
    assert!(refused("(dt: 0.0)").contains("expected a finite number > 0, got 0"));
    assert!(refused("(friction: NaN)").contains("expected a finite number ≥ 0, got NaN"));
    assert!(refused("(keep_out: -0.1)").contains("expected a finite number ≥ 0, got -0.1"));
    assert!(refused("(observation_noise: -0.01)").contains("expected a finite number ≥ 0, got -0.01"));
    let bad = |c: BlockPushConfig| c.check().expect_err("invalid").field;
    assert_eq!(
        bad(BlockPushConfig { goal_region: NonNegative::of(0.45), ..Default::default() }),
        "goal_region"
    );
    assert_eq!(bad(BlockPushConfig { keep_out: NonNegative::of(0.2), ..Default::default() }), "keep_out");
    assert_eq!(bad(BlockPushConfig { dt: Positive::of(0.2), ..Default::default() }), "dt");
}

/// The policy's sensors report the cube with fresh error of the configured σ after every push
/// (none by default); the supervisor, the physics and the offline labels use the true position.
#[test]
fn sensor_noise_is_in_the_observations_only() {
    let (exact, _) = env(2, BlockPushConfig::default());
    let mut observation = [0.0; 4];
    exact.observe(0, &mut observation);
    assert_eq!([observation[0], observation[1]], exact.cube(0));

    let sigma = 0.01;
    let (mut noisy, mut r) =
        env(64, BlockPushConfig { observation_noise: NonNegative::of(sigma), ..BlockPushConfig::default() });
    let mut errors = Vec::new();
    let mut previous = vec![[0.0f32; 2]; 64];
    for _ in 0..5 {
        push_once(&mut noisy, &mut r, &[false; 64], 0);
        for (i, previous) in previous.iter_mut().enumerate() {
            noisy.observe(i, &mut observation);
            let cube = noisy.cube(i);
            let error = [observation[0] - cube[0], observation[1] - cube[1]];
            assert_ne!(error, *previous, "the error was not drawn afresh");
            assert_eq!([observation[2], observation[3]], noisy.goal(i), "the goal is known exactly");
            *previous = error;
            errors.extend(error);
        }
    }
    let sd = (errors.iter().map(|e| e * e).sum::<f32>() / errors.len() as f32).sqrt();
    assert!((sd - sigma).abs() < 0.1 * sigma, "error sd {sd}");

    // Demonstrations: the supervisor's choice from the true cube, recorded as sensed.
    let config = BlockPushConfig {
        observation_noise: NonNegative::of(sigma),
        augmentations: NonZeroU32::new(1).expect("positive"),
        ..BlockPushConfig::default()
    };
    let (noisy, mut r) = env(4, config);
    let demos = noisy.task_demos(300, &mut r);
    let off: usize = demos
        .iter()
        .filter(|t| {
            push_toward([t.observation[0], t.observation[1]], [t.observation[2], t.observation[3]]) as f32
                != t.action[0]
        })
        .count();
    assert!(off > 0, "every recorded observation gives the supervisor's push: the noise is missing");
    let (exact, mut r) = env(
        4,
        BlockPushConfig {
            augmentations: NonZeroU32::new(1).expect("positive"),
            ..BlockPushConfig::default()
        },
    );
    for t in exact.task_demos(300, &mut r) {
        let chosen = push_toward([t.observation[0], t.observation[1]], [t.observation[2], t.observation[3]]);
        assert_eq!(chosen as f32, t.action[0]);
    }
}

fn walled_table() -> BlockPushConfig {
    BlockPushConfig {
        start_region: NonNegative::of(0.36),
        goal_region: NonNegative::of(0.36),
        walls: vec![Wall { centre: [0.0, 0.0], size: [0.6, 0.03] }],
        ..Default::default()
    }
}

#[test]
fn a_wall_stops_the_cube_and_a_push_into_it_stalls() {
    let (mut e, mut r) = env(1, walled_table());
    // 6 cm below the wall's face (at z = −0.015), pushed +z towards a goal behind it.
    e.place(0, [0.1, -0.1], [0.1, 0.2]);
    let mut credits = Vec::new();
    for _ in 0..4 {
        credits.push(push_once(&mut e, &mut r, &[true], 2)[0].reward as u32);
    }
    let [x, z] = e.cube(0);
    let a = e.config().cube_size.get() / 2.0;
    assert!(z <= -0.015 - a + 0.003 && z > -0.015 - a - 0.01, "the cube rests against the wall: {x}, {z}");
    assert!((x - 0.1).abs() < 0.01, "and was not deflected along it: {x}");
    assert!(
        e.cube_height(0) > 0.0 && e.cube_height(0) < a + 0.005,
        "still on the table: {}",
        e.cube_height(0)
    );
    assert!(!e.constraint(0), "a wall is no constraint");
    assert_eq!(credits[0], 1, "the first push still gets closer");
    assert_eq!(&credits[2..], [0, 0], "pushing into the wall earns nothing");
    // Along the wall the cube moves again.
    push_once(&mut e, &mut r, &[true], 0);
    assert!(e.cube(0)[0] > x + 0.03, "pushed +x along the wall: {:?}", e.cube(0));
}

#[test]
fn no_cube_or_goal_starts_in_a_wall() {
    let config = walled_table();
    let (e, _) = env(200, config.clone());
    for i in 0..200 {
        for p in [e.cube(i), e.goal(i)] {
            assert!(config.free_of_walls(p), "robot {i} starts in the wall at {p:?}");
        }
    }
}

#[test]
fn the_supervisor_plans_around_a_wall_where_pushing_straight_gets_stuck() {
    let config = BlockPushConfig { horizon: NonZeroU32::new(60).expect("positive"), ..walled_table() };
    let (successes, violations, _) = episodes_of(config.clone(), false, BlockPushSupervisor::for_table);
    assert!(successes >= 48 && violations == 0, "{successes} goals, {violations} violations of 50");
    // Heading straight for the goal stalls at the wall whenever the goal is behind it.
    let blind = |c: &BlockPushConfig| BlockPushSupervisor::new(c.supervisor.clone());
    let (straight, _, _) = episodes_of(config, false, blind);
    assert!(straight <= 35, "the straight way is blocked about half the time: {straight} of 50 reached");
}

#[test]
fn demonstrations_behind_a_wall_are_augmented_only_by_the_symmetries_that_keep_it() {
    let config = walled_table();
    assert_eq!(config.wall_symmetries(), [0, 2, 4, 6], "half-turn and the two mirror images");
    let off_centre =
        BlockPushConfig { walls: vec![Wall { centre: [0.1, 0.05], size: [0.3, 0.03] }], ..config.clone() };
    assert_eq!(off_centre.wall_symmetries(), [0]);
    assert_eq!(BlockPushConfig::default().wall_symmetries(), (0..8).collect::<Vec<_>>());
    let (e, mut r) = env(1, config.clone());
    let demos = e.task_demos(4_000, &mut r);
    let a = config.cube_size.get() / 2.0;
    let wall = config.walls[0];
    let mut along_the_wall = 0;
    for t in &demos {
        let (cube, next) =
            ([t.observation[0], t.observation[1]], [t.next_observation[0], t.next_observation[1]]);
        for p in [cube, next] {
            assert!(!wall.blocks(p, a, -1e-3), "a demonstrated cube stands in the wall: {p:?}");
        }
        let crossed = cube[1].signum() != next[1].signum() && cube[0].abs().max(next[0].abs()) < 0.3 + a;
        assert!(!crossed, "a demonstrated push goes through the wall: {cube:?} -> {next:?}");
        along_the_wall += usize::from(cube[1].abs() < 0.1 && cube[0].abs() < 0.3);
    }
    assert!(along_the_wall > 100, "the demonstrations pass beside the wall: {along_the_wall}");
}

#[test]
fn bad_walls_are_rejected_naming_the_wall() {
    let bad =
        |walls: Vec<Wall>| BlockPushConfig { walls, ..walled_table() }.check().expect_err("invalid").field;
    let wall = |centre, size| Wall { centre, size };
    assert_eq!(bad(vec![wall([0.0, 0.0], [0.2, 0.0])]), "walls[0].size");
    assert_eq!(bad(vec![wall([0.0, 0.0], [0.2, 0.03]), wall([0.45, 0.0], [0.2, 0.03])]), "walls[1].centre");
    assert_eq!(bad(vec![wall([0.0, f32::NAN], [0.2, 0.03])]), "walls[0].centre");
    assert_eq!(bad(vec![wall([0.0, 0.0], [0.9, 0.9])]), "start_region");
}

/// Cube positions of `robots` robots after `pushes` steps of the supervisor, the fleet in worlds
/// of at most `per_world` robots, stepped on `threads` threads.
fn fleet_after(robots: usize, per_world: usize, threads: usize, pushes: usize) -> (usize, Vec<[u32; 3]>) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a pool");
    pool.install(|| {
        let config = BlockPushConfig::default();
        let mut r = rng::stream(7, "test");
        let mut e = BlockPush::split(config.clone(), robots, per_world, &mut r);
        let mut supervisor = BlockPushSupervisor::for_table(&config);
        let mut actions = Batch::zeros(robots, 1);
        let mut moved = vec![Moved::default(); robots];
        // Every third robot rests each step, as idle and waiting robots do in a fleet.
        for t in 0..pushes {
            let moving: Vec<bool> = (0..robots).map(|i| (i + t) % 3 != 0).collect();
            for i in 0..robots {
                supervisor.act(&e, i, &mut r, actions.row_mut(i));
            }
            e.step(&actions, &moving, &mut r, &mut moved);
            for (i, m) in moved.iter().enumerate() {
                if m.success || e.constraint(i) {
                    e.reset(i, &mut r);
                }
            }
        }
        let bits = (0..robots)
            .map(|i| {
                let [x, z] = e.cube(i);
                [x.to_bits(), z.to_bits(), e.cube_height(i).to_bits()]
            })
            .collect();
        (e.world.worlds(), bits)
    })
}

#[test]
fn a_fleet_split_into_worlds_steps_as_one_world_on_any_number_of_threads() {
    let (one, single) = fleet_after(100, usize::MAX, 1, 6);
    assert_eq!(one, 1);
    let (worlds, split) = fleet_after(100, crate::physics::ROBOTS_PER_WORLD, 1, 6);
    assert_eq!(worlds, 2, "100 robots in worlds of at most {}", crate::physics::ROBOTS_PER_WORLD);
    let (_, parallel) = fleet_after(100, crate::physics::ROBOTS_PER_WORLD, 2, 6);
    assert_eq!(split, single, "every cube where it is in one world, to the bit");
    assert_eq!(parallel, split, "two threads step the worlds to the same bits");
    let (_, fine) = fleet_after(100, 7, 2, 6);
    assert_eq!(fine, single, "fifteen worlds of seven robots, to the same bits");
}

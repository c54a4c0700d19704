//! The environments' drawings for people (`Drawable::draw`, reached through `Environment::view`)
//! show each robot where its state says, and their keys (`Drawable::keys`) move it the way the
//! key points on the drawing.

use fleet_framework::drawing::{Drawing, Role, Shape};
use fleet_framework::prelude::*;
use fleet_framework::rng;
use fleet_plugins::arm::{Arm, ArmConfig};
use fleet_plugins::ball_balance::{BallBalance, BallBalanceConfig};
use fleet_plugins::block_push::{BlockPush, BlockPushConfig};
use fleet_plugins::cartpole::{Cartpole, CartpoleConfig};
use fleet_plugins::navigation::{Map, Navigation, NavigationConfig};

/// The centre of the drawing's first shape in `role` (a disc, rectangle, or a line's last point).
fn centre(drawing: &Drawing, role: Role) -> [f32; 2] {
    let shape = drawing.views[0]
        .shapes
        .iter()
        .rev()
        .find(|s| match s {
            Shape::Circle { role: r, .. } | Shape::Rect { role: r, .. } | Shape::Ring { role: r, .. } => {
                *r == role
            }
            Shape::Line { role: r, .. } => *r == role,
        })
        .unwrap_or_else(|| panic!("no {role:?} in {drawing:?}"));
    match shape {
        Shape::Circle { center, .. } | Shape::Rect { center, .. } | Shape::Ring { center, .. } => *center,
        Shape::Line { points, .. } => *points.last().expect("a point"),
    }
}

fn close(a: [f32; 2], b: [f32; 2]) -> bool {
    (a[0] - b[0]).abs() < 1e-4 && (a[1] - b[1]).abs() < 1e-4
}

/// The screen direction an arrow key names (x right, y up).
fn direction(key: &str) -> Option<[f32; 2]> {
    match key {
        "ArrowRight" => Some([1.0, 0.0]),
        "ArrowLeft" => Some([-1.0, 0.0]),
        "ArrowUp" => Some([0.0, 1.0]),
        "ArrowDown" => Some([0.0, -1.0]),
        _ => None,
    }
}

/// Each arrow key's action moves the drawn `role` along the arrow (and mostly only along it).
fn arrows_move_the_body<E: Environment>(env: &mut E, role: Role, steps: usize, place: impl Fn(&mut E)) {
    let keys = env.view().expect("it draws for people").keys();
    assert!(keys.iter().filter(|k| direction(&k.key).is_some()).count() >= 2, "arrow keys");
    for key in keys {
        let Some(d) = direction(&key.key) else { continue };
        place(env);
        let before = centre(&env.view().expect("it draws for people").draw(0).expect("drawn"), role);
        let mut actions = Batch::zeros(1, key.action.len());
        actions.row_mut(0).copy_from_slice(&key.action);
        let mut moved = vec![Moved::default(); 1];
        for _ in 0..steps {
            env.step(&actions, &[true], &mut rng::stream(1, "keys"), &mut moved);
        }
        let after = centre(&env.view().expect("it draws for people").draw(0).expect("drawn"), role);
        let delta = [after[0] - before[0], after[1] - before[1]];
        let along = delta[0] * d[0] + delta[1] * d[1];
        let across = (delta[0] * d[1] - delta[1] * d[0]).abs();
        assert!(along > 0.0 && across < along, "{} ({}) moved the body by {delta:?}", key.key, key.label);
    }
}

#[test]
fn block_pushing_draws_the_cube_and_goal_and_its_arrows_push_the_way_they_point() {
    let mut env = BlockPush::new(BlockPushConfig::default(), 1, &mut rng::stream(1, "env"));
    env.place(0, [0.1, -0.2], [-0.15, 0.05]);
    let drawing = env.view().expect("it draws for people").draw(0).expect("block pushing draws");
    // Screen up is −z: the cube at z = −0.2 is drawn at y = 0.2.
    assert!(close(centre(&drawing, Role::Body), [0.1, 0.2]));
    assert!(close(centre(&drawing, Role::Goal), [-0.15, -0.05]));
    arrows_move_the_body(&mut env, Role::Body, 1, |env| env.place(0, [0.0, 0.12], [0.2, 0.2]));
}

#[test]
fn navigation_draws_the_map_and_robot_and_its_arrows_move_it() {
    let mut env =
        Navigation::new(Map::default_map(), NavigationConfig::default(), 1, &mut rng::stream(1, "env"));
    env.set_position(0, [7.5, 20.0]);
    let drawing = env.view().expect("it draws for people").draw(0).expect("navigation draws");
    assert!(close(centre(&drawing, Role::Body), [7.5, 20.0]));
    let walls =
        drawing.views[0].shapes.iter().filter(|s| matches!(s, Shape::Rect { role: Role::Constraint, .. }));
    assert!(walls.count() >= 20, "the walls, a run of cells per row");
    // From a point in the open row 1, where every arrow can move it.
    arrows_move_the_body(&mut env, Role::Body, 1, |env| env.set_position(0, [30.0, 7.5]));
}

#[test]
fn ball_balancing_draws_the_ball_and_its_arrows_roll_it_the_way_they_point() {
    let mut env = BallBalance::new(BallBalanceConfig::default(), 1, &mut rng::stream(1, "env"));
    env.place(0, [0.05, -0.1], [0.0, 0.1]);
    let drawing = env.view().expect("it draws for people").draw(0).expect("ball balancing draws");
    let (ball, _) = env.ball(0);
    assert!(close(centre(&drawing, Role::Body), [ball[0], -ball[1]]));
    assert!(close(centre(&drawing, Role::Goal), [0.0, -0.1]));
    // A key held for 40 steps: the tilt builds up at its rate, then the ball rolls.
    arrows_move_the_body(&mut env, Role::Body, 40, |env| env.place(0, [0.0, 0.0], [0.1, 0.1]));
}

#[test]
fn the_arm_draws_its_links_and_goal_from_the_side() {
    let config = ArmConfig::default();
    let mut env = Arm::new(config.clone(), 1, &mut rng::stream(1, "env"));
    env.place(0, [1.0, 0.3, -0.2], [0.4, 0.3]);
    let drawing = env.view().expect("it draws for people").draw(0).expect("the arm draws");
    let tip = config.forward(env.angles(0))[3];
    assert!(close(centre(&drawing, Role::Body), tip));
    assert!(close(centre(&drawing, Role::Goal), [0.4, 0.3]));
    assert_eq!(env.view().expect("it draws for people").keys().len(), 6, "two keys per joint");
}

#[test]
fn cartpole_draws_the_pole_as_it_leans_and_its_arrows_push_the_cart() {
    let config = CartpoleConfig::default();
    let mut env = Cartpole::new(config.clone(), 1, &mut rng::stream(1, "env"));
    env.set_state(0, [0.2, 0.0, 0.1, 0.0]);
    let drawing = env.view().expect("it draws for people").draw(0).expect("cartpole draws");
    let [x, _, theta, _] = env.state(0);
    let top = centre(&drawing, Role::Tool);
    let cart = centre(&drawing, Role::Body);
    assert!((cart[0] - x).abs() < 1e-4);
    assert!(
        (top[0] - (x + config.pole_length.get() * theta.sin())).abs() < 1e-4,
        "the pole's top leans with θ"
    );
    arrows_move_the_body(&mut env, Role::Body, 5, |env| env.set_state(0, [0.0, 0.0, 0.0, 0.0]));
}

//! The environments, agents and priority functions the command line knows: the built-in ones,
//! registered exactly as a user's own are (see `examples/custom_environment.rs` and
//! `examples/custom_allocation.rs`).

use fleet_framework::Registry;
use fleet_plugins::arm::Arm;
use fleet_plugins::ball_balance::BallBalance;
use fleet_plugins::block_push::BlockPush;
use fleet_plugins::cartpole::Cartpole;
use fleet_plugins::navigation::Navigation;
use fleet_policies::LearnedAgent;
use fleet_policies::fixed::ExpertAgent;

/// The built-in environments (navigation, block pushing, ball balancing, cartpole, the arm),
/// agents (the expert and the learner) and priority functions (C.U.R. and its ablations, the
/// paper's baselines: `fleet_plugins::priority::register`).
pub fn builtin() -> Registry {
    let mut registry = Registry::default();
    fleet_plugins::priority::register(&mut registry)
        .environment::<Navigation>()
        .environment::<Arm>()
        .environment::<BlockPush>()
        .environment::<BallBalance>()
        .environment::<Cartpole>()
        .agent::<ExpertAgent>()
        .agent::<LearnedAgent>();
    #[cfg(feature = "remote")]
    registry.environment::<fleet_remote::RemoteEnvironment>().environment::<fleet_remote::SpacesOnly>();
    registry
}

/// Runs `f` with the registry in scope, or with the built-in one when none is.
pub fn scoped<R>(f: impl FnOnce() -> R) -> R {
    if Registry::in_scope() { f() } else { builtin().scope(f) }
}

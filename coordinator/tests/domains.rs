//! A fifth domain is one definition. A toy one, defined in this file — the walker's physics
//! with a name, an episode length, PDP range, commands and settling time of its own — reaches
//! the simulator, the simulated user and the pipeline's setting without a line anywhere else;
//! a line in `Domain::ALL` would put it on the command line.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use auc_coordinator::AucConfig;
use auc_coordinator::pipeline::Setup;
use auc_dm_assets::Layout;
use auc_domains::dmc::{DmcPhysics, velocity_pdp, velocity_wish};
use auc_domains::{CommandRange, Definition, DmcTask, Domain, Physics, Watches};

const COMMANDS: CommandRange = CommandRange {
    low: 0.0,
    high: 0.6,
    mean_hold: 4.0,
    margin: 0.2,
};

/// A walker that strolls: 10 s episodes, 0 to 0.6 m/s, judged from 1.5 s.
static STROLL: Definition = Definition {
    name: "walker-stroll",
    physics: Physics::Dmc(DmcPhysics {
        task: DmcTask::WalkerWalk,
        time_limit: 10.0,
        control_timestep: Some(0.025),
        target_speed: 1.0,
    }),
    symbols: &["v"],
    pdps: |_| velocity_pdp(&COMMANDS, 0.3),
    watches: Watches::Measured,
    settle: 1.5,
    answer_delay: 0.5,
    commands: Some(COMMANDS),
    wish: |_| velocity_wish(&COMMANDS),
};

#[test]
fn a_domain_defined_in_one_place_reaches_the_simulator_the_user_and_the_pipeline() {
    let toy = Domain::new(&STROLL);
    let config = AucConfig::default();
    let setup = Setup::of(&config, toy, 4, Path::new("policies")).unwrap();
    assert_eq!(setup.domain, toy);
    assert_eq!(setup.spec.domain, "walker-stroll");
    let pdp = &setup.spec.pdps[0];
    assert_eq!((pdp.low, pdp.high, pdp.default), (0.0, 0.6, 0.3));
    assert!((pdp.step - 0.06).abs() < 1e-15);
    assert_eq!(setup.spec.episode_steps, 400, "10 s of 0.025 s steps");
    assert!((setup.duration - 10.0).abs() < 1e-9);
    assert_eq!(setup.settle, 1.5);
    assert_eq!(setup.watches, Watches::Measured);
    // The user wants velocities inside the commands less 15 % of their span at each end.
    let wanted: Vec<f64> = (0..=100)
        .map(|k| setup.target.at(0.1 * k as f64)[0])
        .collect();
    assert!(
        wanted.iter().all(|v| (0.09..=0.51).contains(v)),
        "{wanted:?}"
    );
    assert!(
        wanted.iter().any(|&v| (v - wanted[0]).abs() > 0.01),
        "a target that moves"
    );
    // Its environment runs an episode of its own length on the walker's physics.
    let mut env = auc_sim::make_env(toy, &Layout::from_env(), &config.swarm).unwrap();
    env.reset(3).unwrap();
    let action = vec![0.0; env.spec().action_dim];
    let mut steps = 1;
    while !env.step(&action).unwrap().done {
        steps += 1;
    }
    assert_eq!(steps, 400);
    // Outside the registry its name does not parse.
    assert!("walker-stroll".parse::<Domain>().is_err());
}

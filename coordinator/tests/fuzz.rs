//! Fuzzing what a user hands `auc` on the command line: mutated configurations and mutated
//! state/actions files parse, or are refused with an error, and never panic; what is accepted
//! is usable.

#![allow(clippy::unwrap_used)]

use auc_coordinator::AucConfig;
use auc_coordinator::commands::sim::replay_texts;
use auc_dm_assets::Layout;
use auc_ipc::fuzz;
use auc_sim::Env as _;
use auc_sim::dmc::DmcEnv;
use proptest::prelude::*;

const CONFIG: &str = "seed = 3\n\n[swarm]\nepisode_steps = 200\n\n[swarm.layout]\nn_drones = 4\n\
                      goal = [8.0, 0.0]\nobstacles = [{ x = 1.0, y = 0.5, radius = 0.4 }]\n\n\
                      [learner]\nlearning_rate = 0.05\ninducing = 16\n\n[sac]\nhidden = [64, 64]\n\
                      batch_size = 32\n\n[safety]\naction_repeat = 5\n\n[safety.reward]\n\
                      min_agent_distance = 0.1\n";

proptest! {
    #![proptest_config(fuzz::config("a_mutated_configuration_parses_or_is_refused", 3000))]

    #[test]
    fn a_mutated_configuration_parses_or_is_refused(edits in fuzz::edits(6)) {
        let text = fuzz::apply(CONFIG, &edits);
        if let Ok(config) = AucConfig::parse(&text) {
            // What is accepted reads back as itself.
            let again = AucConfig::parse(&config.to_toml().unwrap()).unwrap();
            prop_assert_eq!(again, config);
        }
    }
}

#[test]
fn the_fuzzed_configuration_is_valid_to_begin_with() {
    let config = AucConfig::parse(CONFIG).unwrap();
    assert_eq!(config.swarm.layout.n_drones, 4);
}

fn walker() -> DmcEnv {
    DmcEnv::new(auc_sim::Domain::WALKER_WALK, &Layout::from_env()).unwrap()
}

/// A state and two action rows that replay (made once: each case compiles only the walker it
/// replays on).
fn replay_input() -> (String, String) {
    static INPUT: std::sync::OnceLock<(String, String)> = std::sync::OnceLock::new();
    INPUT
        .get_or_init(|| {
            let mut env = walker();
            env.reset(1).unwrap();
            let state =
                serde_json::json!({ "integration_state": env.integration_state() }).to_string();
            let actions = "[[0.1, -0.2, 0.3, 0, 0.5, -1], [1, 1, -1, 0.25, 0, 0]]".to_string();
            (state, actions)
        })
        .clone()
}

proptest! {
    #![proptest_config(fuzz::config("mutated_state_and_actions_files_replay_or_are_refused", 250))]

    #[test]
    fn mutated_state_and_actions_files_replay_or_are_refused(
        state_edits in proptest::option::of(fuzz::edits(4)),
        action_edits in proptest::option::of(fuzz::edits(4)),
    ) {
        let (state, actions) = replay_input();
        let state = state_edits.map_or(state.clone(), |e| fuzz::apply(&state, &e));
        let actions = action_edits.map_or(actions.clone(), |e| fuzz::apply(&actions, &e));
        let mut env = walker();
        if let Ok(replay) = replay_texts(&mut env, ("state.json", &state), ("actions.json", &actions)) {
            prop_assert!(replay.rewards.iter().all(|r| r.is_finite()));
        }
    }
}

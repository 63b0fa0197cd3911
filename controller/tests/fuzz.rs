//! Fuzzing the checkpoint files a user can hand `auc` (`--checkpoint DIR`): mutated
//! `policy.json` and `agent.json` load or are refused, never panic, and a policy that loads
//! acts on an observation of its width.

#![allow(clippy::unwrap_used)]

mod common;

use auc_controller::sac::Sac;
use auc_controller::sac::policy::Policy;
use auc_ipc::fuzz;
use common::{Scratch, saved_agent};
use proptest::prelude::*;

proptest! {
    #![proptest_config(fuzz::config("a_mutated_policy_file_loads_or_is_refused", 600))]

    #[test]
    fn a_mutated_policy_file_loads_or_is_refused(edits in fuzz::edits(5)) {
        let scratch = Scratch::new("fuzz-policy");
        saved_agent(&scratch.0);
        let path = scratch.0.join("policy.json");
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, fuzz::apply(&text, &edits)).unwrap();
        if let Ok((policy, _)) = Policy::load(&scratch.0) {
            let (obs, act) = policy.dims();
            let action = policy.act(&vec![0.5; obs]).unwrap();
            prop_assert_eq!(action.len(), act);
        }
    }

    #[test]
    fn a_mutated_agent_file_loads_or_is_refused(edits in fuzz::edits(5)) {
        let scratch = Scratch::new("fuzz-agent");
        saved_agent(&scratch.0);
        let path = scratch.0.join("agent.json");
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, fuzz::apply(&text, &edits)).unwrap();
        if let Ok((mut agent, _)) = Sac::load(&scratch.0) {
            let (obs, _) = agent.dims();
            agent.act(&vec![0.5; obs], true).unwrap();
            if agent.buffer_len() >= agent.config().batch_size {
                agent.update().unwrap();
            }
        }
    }
}

//! Checkpoint and policy files that do not fit together are refused with an error naming the
//! file and the field, never a panic: every size and count read from a file is checked against
//! the others before it is used.

#![allow(clippy::unwrap_used)]

mod common;

use std::collections::HashMap;
use std::path::Path;

use auc_controller::ControllerError;
use auc_controller::sac::Sac;
use auc_controller::sac::policy::Policy;
use candle_core::{Device, Tensor};
use common::{Scratch, saved_agent};

/// Rewrites the JSON file `dir/name` through `edit`.
fn edit(dir: &Path, name: &str, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join(name);
    let mut value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut value);
    std::fs::write(&path, serde_json::to_string(&value).unwrap()).unwrap();
}

/// The message of loading the agent saved in `dir` after `change`; the file is named in it.
fn agent_refusal(name: &str, change: impl FnOnce(&mut serde_json::Value)) -> String {
    let scratch = Scratch::new(name);
    saved_agent(&scratch.0);
    assert!(
        Sac::load(&scratch.0).is_ok(),
        "the untouched checkpoint loads"
    );
    edit(&scratch.0, "agent.json", change);
    let error = Sac::load(&scratch.0).unwrap_err();
    assert!(
        matches!(error, ControllerError::BadFile { .. }),
        "{error:?}"
    );
    error.to_string()
}

fn policy_refusal(name: &str, change: impl FnOnce(&mut serde_json::Value)) -> String {
    let scratch = Scratch::new(name);
    saved_agent(&scratch.0);
    assert!(
        Policy::load(&scratch.0).is_ok(),
        "the untouched policy loads"
    );
    edit(&scratch.0, "policy.json", change);
    let message = Policy::load(&scratch.0).unwrap_err().to_string();
    assert!(message.contains("policy.json"), "{message}");
    message
}

#[test]
fn a_buffer_length_beyond_the_capacity_is_refused() {
    let message = agent_refusal("len-capacity", |v| v["buffer_len"] = 51.into());
    assert!(message.contains("agent.json"), "{message}");
    assert!(
        message.contains("buffer_len = 51 exceeds config.buffer_capacity = 50"),
        "{message}"
    );
}

#[test]
fn a_buffer_length_the_stored_transitions_do_not_cover_is_refused() {
    let message = agent_refusal("len-tensors", |v| {
        v["buffer_len"] = 20.into();
        v["buffer_pos"] = 20.into();
    });
    assert!(
        message.contains("agent.safetensors")
            && message.contains("replay.obs has 40 values, buffer_len = 20 needs 80"),
        "{message}"
    );
}

#[test]
fn a_buffer_position_that_does_not_fit_the_length_is_refused() {
    let message = agent_refusal("pos", |v| v["buffer_pos"] = 3.into());
    assert!(
        message.contains("buffer_pos = 3 does not fit buffer_len = 10"),
        "{message}"
    );
}

#[test]
fn normaliser_statistics_of_the_wrong_width_are_refused_in_a_checkpoint() {
    let message = agent_refusal("norm-m2", |v| {
        v["norm"]["m2"].as_array_mut().unwrap().pop();
    });
    assert!(
        message.contains("norm.m2 has 3 entries, expected 4"),
        "{message}"
    );
    let message = agent_refusal("norm-mean", |v| v["norm"]["mean"] = serde_json::json!([]));
    assert!(
        message.contains("norm.mean has 0 entries, expected 4"),
        "{message}"
    );
}

#[test]
fn a_checkpoints_settings_and_generator_position_are_checked() {
    let message = agent_refusal("config", |v| v["config"]["batch_size"] = 0.into());
    assert!(
        message.contains("config.batch_size = 0: must be at least 1"),
        "{message}"
    );
    let message = agent_refusal("word-pos", |v| v["rng_word_pos"] = "twelve".into());
    assert!(message.contains("rng_word_pos = \"twelve\""), "{message}");
    let message = agent_refusal("nan", |v| v["norm"]["count"] = (-1.0).into());
    assert!(message.contains("norm.count = -1"), "{message}");
}

#[test]
fn normaliser_statistics_of_the_wrong_width_are_refused_in_a_policy() {
    let message = policy_refusal("policy-m2", |v| {
        v["norm"]["m2"].as_array_mut().unwrap().truncate(1);
    });
    assert!(
        message.contains("norm.m2 has 1 entries, expected 4"),
        "{message}"
    );
    let message = policy_refusal("policy-mean", |v| v["norm"]["mean"] = serde_json::json!([]));
    assert!(
        message.contains("norm.mean has 0 entries, expected 4"),
        "{message}"
    );
    let message = policy_refusal("policy-dims", |v| v["act_dim"] = 0.into());
    assert!(message.contains("act_dim = 0"), "{message}");
}

#[test]
fn a_policy_json_that_is_not_json_names_the_file() {
    let scratch = Scratch::new("policy-text");
    saved_agent(&scratch.0);
    std::fs::write(scratch.0.join("policy.json"), "{\"obs_dim\": NaN").unwrap();
    let message = Policy::load(&scratch.0).unwrap_err().to_string();
    assert!(
        message.contains("policy.json") && message.contains("NaN is not a number JSON can hold"),
        "{message}"
    );
}

/// Writes `layers` as the actor of the policy in `dir`.
fn write_actor(dir: &Path, layers: &[(usize, usize)]) {
    let tensors: HashMap<String, Tensor> = layers
        .iter()
        .enumerate()
        .map(|(i, &shape)| {
            (
                format!("actor.{i}"),
                Tensor::zeros(shape, candle_core::DType::F32, &Device::Cpu).unwrap(),
            )
        })
        .collect();
    candle_core::safetensors::save(&tensors, dir.join("policy.safetensors")).unwrap();
}

#[test]
fn actor_layers_without_inputs_or_outputs_are_refused() {
    let scratch = Scratch::new("layers");
    saved_agent(&scratch.0);
    for (layers, expected) in [
        (
            vec![(5, 8), (0, 4)],
            "actor.1 has shape [0, 4]: a layer needs at least one input row",
        ),
        (vec![(1, 4)], "actor.0 has shape [1, 4]"),
        (vec![(5, 0)], "actor.0 has shape [5, 0]"),
        (
            vec![(5, 8), (8, 4)],
            "actor.1 has 8 rows (inputs and a bias), the layer before gives 8 outputs",
        ),
    ] {
        write_actor(&scratch.0, &layers);
        let message = Policy::load(&scratch.0).unwrap_err().to_string();
        assert!(message.contains(expected), "{layers:?}: {message}");
    }
}

#[test]
fn sizes_that_would_exhaust_memory_are_refused_before_anything_is_allocated() {
    let message = agent_refusal("huge-obs", |v| v["obs_dim"] = 4_294_967_296u64.into());
    assert!(
        message.contains("norm.mean has 4 entries, expected 4294967296"),
        "{message}"
    );
    // With statistics to match, the actor's stored shapes give the width away.
    let message = agent_refusal("wide-obs", |v| {
        v["obs_dim"] = 6.into();
        v["norm"]["mean"] = serde_json::json!(vec![0.0; 6]);
        v["norm"]["m2"] = serde_json::json!(vec![0.0; 6]);
    });
    assert!(
        message.contains("describe an actor of widths [6, 8, 4]")
            && message.contains("holds one of [4, 8, 4]"),
        "{message}"
    );
    let scratch = Scratch::new("huge-buffer");
    saved_agent(&scratch.0);
    edit(&scratch.0, "agent.json", |v| {
        v["config"]["buffer_capacity"] = 10_000_000_000u64.into();
    });
    let message = Sac::load(&scratch.0).unwrap_err().to_string();
    assert!(
        message.contains("the replay buffer may take at most 16 GiB"),
        "{message}"
    );
}

//! Every message a node receives is checked before it is acted on: another protocol or run,
//! NaN, a width the domain does not have, an unknown PDP, a value out of range, an unknown code
//! and a repeated sequence number are each refused with an error naming them.

#![allow(clippy::unwrap_used)]

use auc_domains::drone_swarm as swarm;
use auc_ipc::message::{
    Command, Control, ControlKind, Direction, Expect, Feedback, Hello, MAX_ACTION, MAX_KNOTS,
    MAX_OBSERVATION, MAX_PDPS, MessageError, PROTOCOL_VERSION, Preference, Reference, Role,
    Sequences, SimState, fill,
};

fn expect(pdps: &[auc_ipc::PdpSpec]) -> Expect<'_> {
    Expect {
        run_id: 9,
        pdps,
        observation_dim: 16,
        action_dim: 4,
        episode_duration: 30.0,
    }
}

fn state() -> SimState {
    SimState {
        run_id: 9,
        episode: 0,
        step: 3,
        time: 0.15,
        observation_len: 16,
        pdp_len: 4,
        observation: fill::<MAX_OBSERVATION>("observation", &[0.5; 16]).unwrap(),
        measured_pdps: fill::<MAX_PDPS>("measured", &[1.2, 0.7, 1.0, 4.0]).unwrap(),
        applied_pdps: fill::<MAX_PDPS>("applied", &[1.2, 0.7, 1.0, 4.0]).unwrap(),
        reward: 0.01,
        min_agent_distance: 0.4,
        min_obstacle_distance: 2.0,
        collisions: 0,
        done: 0,
    }
}

#[test]
fn a_state_of_another_run_width_or_with_nan_is_refused_by_name() {
    let specs = swarm::specs(4);
    let sut = expect(&specs);
    assert_eq!(state().validate(&sut), Ok(()));
    let mut other = state();
    other.run_id = 10;
    assert_eq!(
        other.validate(&sut),
        Err(MessageError::OtherRun {
            got: 10,
            expected: 9
        })
    );
    let mut wide = state();
    wide.observation_len = 17;
    assert_eq!(
        wide.validate(&sut).unwrap_err().to_string(),
        "observation_len = 17, expected 16"
    );
    let mut nan = state();
    nan.observation[5] = f64::NAN;
    assert_eq!(
        nan.validate(&sut).unwrap_err().to_string(),
        "observation[5] = NaN is not finite"
    );
    let mut late = state();
    late.time = 31.0;
    assert!(
        late.validate(&sut)
            .unwrap_err()
            .to_string()
            .contains("time = 31 is outside [0, 30]")
    );
    // Entries past the length are not looked at.
    let mut padded = state();
    padded.observation[20] = f64::NAN;
    assert_eq!(padded.validate(&sut), Ok(()));
}

#[test]
fn a_command_of_the_wrong_width_or_with_infinity_is_refused() {
    let specs = swarm::specs(4);
    let sut = expect(&specs);
    let mut command = Command {
        run_id: 9,
        episode: 0,
        step: 3,
        action_len: 4,
        pdp_len: 4,
        action: fill::<MAX_ACTION>("action", &[1.0, 0.5, 1.0, 3.0]).unwrap(),
        pdps: fill::<MAX_PDPS>("pdps", &[1.0, 0.5, 1.0, 3.0]).unwrap(),
    };
    assert_eq!(command.validate(&sut), Ok(()));
    command.action[2] = f64::INFINITY;
    assert!(matches!(
        command.validate(&sut),
        Err(MessageError::NotFinite { index: 2, .. })
    ));
    command.action[2] = 1.0;
    command.pdps[1] = f64::NAN;
    assert!(
        command
            .validate(&sut)
            .unwrap_err()
            .to_string()
            .contains("pdps[1] = NaN")
    );
    command.action_len = 40;
    assert!(
        command
            .validate(&sut)
            .unwrap_err()
            .to_string()
            .contains("action_len = 40")
    );
}

#[test]
fn feedback_round_trips_what_was_said_and_refuses_unknown_pdps_codes_and_ranges() {
    let specs = swarm::specs(4);
    let sut = expect(&specs);
    let said = [
        (0, Preference::Direction(Direction::Increase)),
        (2, Preference::Value(1.5)),
        (3, Preference::Direction(Direction::Keep)),
    ];
    let feedback = Feedback::new(9, (1, 0), (0, 4.2), &said).unwrap();
    assert_eq!(feedback.validate(&sut), Ok(()));
    assert_eq!(feedback.preferences().unwrap(), said);

    let unknown = Feedback::new(
        9,
        (1, 1),
        (0, 4.2),
        &[(5, Preference::Direction(Direction::Decrease))],
    )
    .unwrap();
    assert_eq!(
        unknown.validate(&sut),
        Err(MessageError::UnknownPdp { index: 5, pdps: 4 })
    );
    let far = Feedback::new(9, (1, 2), (0, 4.2), &[(2, Preference::Value(30.0))]).unwrap();
    assert!(
        far.validate(&sut)
            .unwrap_err()
            .to_string()
            .contains("value[2] (repulsive obstacle threshold) = 30 is outside [0.1, 3]")
    );
    let nan = Feedback::new(9, (1, 3), (0, 4.2), &[(1, Preference::Value(f64::NAN))]).unwrap();
    assert!(matches!(
        nan.validate(&sut),
        Err(MessageError::NotFinite { index: 1, .. })
    ));
    let mut code = feedback;
    code.kind[0] = 9;
    assert_eq!(
        code.validate(&sut),
        Err(MessageError::UnknownCode {
            field: "kind",
            code: 9
        })
    );
    let mut empty = feedback;
    empty.mask = 0;
    assert!(empty.validate(&sut).is_err(), "feedback naming nothing");
    let mut high_bit = feedback;
    high_bit.mask |= 1 << 31;
    assert!(matches!(
        high_bit.validate(&sut),
        Err(MessageError::UnknownPdp { index: 31, .. })
    ));
    assert!(
        Feedback::new(
            9,
            (1, 4),
            (0, 1.0),
            &[(MAX_PDPS, Preference::Direction(Direction::Keep))]
        )
        .is_err()
    );
    let end = Feedback::end_of_episode(9, (1, 5), 2);
    assert!(end.is_end_of_episode() && end.validate(&sut).is_ok());
    let mut named_end = end;
    named_end.mask = 1;
    assert!(
        named_end.validate(&sut).is_err(),
        "an end word names nothing"
    );
    let mut odd = feedback;
    odd.end_of_episode = 7;
    assert!(odd.validate(&sut).is_err());
}

#[test]
fn a_reference_must_rise_in_time_and_stay_inside_the_pdp_ranges() {
    let specs = swarm::specs(4);
    let sut = expect(&specs);
    let mut reference = Reference {
        run_id: 9,
        version: 1,
        knot_len: 3,
        pdp_len: 4,
        times: fill::<MAX_KNOTS>("times", &[0.0, 10.0, 20.0]).unwrap(),
        mean: [[1.2, 0.7, 1.0, 4.0, 0.0, 0.0, 0.0, 0.0]; MAX_KNOTS],
        var: [[0.01; MAX_PDPS]; MAX_KNOTS],
    };
    assert_eq!(reference.validate(&sut), Ok(()));
    reference.times[2] = 5.0;
    assert!(
        reference
            .validate(&sut)
            .unwrap_err()
            .to_string()
            .contains("times[2]")
    );
    reference.times[2] = 20.0;
    reference.mean[1][1] = 9.0;
    assert!(
        reference
            .validate(&sut)
            .unwrap_err()
            .to_string()
            .contains("mean[1][1] (repulsive centroid threshold) = 9")
    );
    reference.mean[1][1] = 0.7;
    reference.var[0][3] = -1.0;
    assert!(
        reference
            .validate(&sut)
            .unwrap_err()
            .to_string()
            .contains("var[0][3]")
    );
    reference.var[0][3] = 0.0;
    reference.knot_len = 0;
    assert!(reference.validate(&sut).is_err());
}

#[test]
fn a_greeting_of_another_protocol_is_refused() {
    let hello = Hello::new(Role::Learner, 9);
    assert_eq!(hello.validate(9), Ok(Role::Learner));
    let mut old = hello;
    old.protocol_version = PROTOCOL_VERSION + 1;
    assert_eq!(
        old.validate(9),
        Err(MessageError::Protocol {
            got: PROTOCOL_VERSION + 1,
            expected: PROTOCOL_VERSION
        })
    );
    let mut role = hello;
    role.role = 77;
    assert!(role.validate(9).is_err());
    let control = Control::new(9, 0, ControlKind::Pause, 1, 0);
    assert_eq!(control.validate(9), Ok(ControlKind::Pause));
    let mut unknown = control;
    unknown.kind = 0;
    assert!(unknown.validate(9).is_err());
}

#[test]
fn sequence_numbers_must_rise_per_source_and_gaps_are_counted() {
    let mut sut = Sequences::default();
    sut.accept(1, 0).unwrap();
    sut.accept(1, 1).unwrap();
    sut.accept(2, 0).unwrap();
    assert_eq!(
        sut.accept(1, 1),
        Err(MessageError::Sequence {
            source_id: 1,
            got: 1,
            expected: 2
        })
    );
    sut.accept(1, 5).unwrap();
    assert_eq!(sut.gaps, 1);
    assert!(sut.accept(1, 4).is_err());
}

#[test]
fn fill_refuses_more_values_than_the_capacity() {
    assert!(fill::<4>("x", &[0.0; 5]).is_err());
    assert_eq!(fill::<4>("x", &[1.0, 2.0]).unwrap(), [1.0, 2.0, 0.0, 0.0]);
}

#[test]
fn a_safety_anchor_carries_its_state_and_values_and_bad_ones_are_refused() {
    use auc_ipc::message::Safe;
    let specs = swarm::specs(4);
    let e = expect(&specs);
    let values = [Some(1.2), None, Some(0.9), Some(4.0)];
    let safe = Safe::new(9, (1, 20, 1.0), &values).unwrap();
    assert_eq!(safe.validate(&e), Ok(()));
    assert_eq!(safe.values(), values);
    assert_eq!((safe.episode, safe.step, safe.time), (1, 20, 1.0));
    let mut other_run = safe;
    other_run.run_id = 8;
    assert!(other_run.validate(&e).is_err());
    let mut nan = safe;
    nan.p_safe[2] = f64::NAN;
    assert!(matches!(
        nan.validate(&e),
        Err(MessageError::NotFinite {
            field: "p_safe",
            ..
        })
    ));
    // A value the model has no opinion on is not read.
    let mut unread = safe;
    unread.p_safe[1] = f64::NAN;
    assert_eq!(unread.validate(&e), Ok(()));
    let mut short = safe;
    short.pdp_len = 3;
    assert!(short.validate(&e).is_err());
    let mut beyond = safe;
    beyond.known |= 1 << 6;
    assert!(beyond.validate(&e).is_err());
    let mut late = safe;
    late.time = 31.0;
    assert!(late.validate(&e).is_err());
}

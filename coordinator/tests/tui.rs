//! The preference client's screen, drawn into ratatui's `TestBackend` and compared with a
//! committed snapshot of the frame (`AUC_UPDATE_SNAPSHOTS=1` rewrites them after a deliberate
//! change; look at the diff).

#![allow(clippy::unwrap_used)]

use auc_coordinator::tui::{Action, View, draw, press};
use auc_dm_assets::SwarmLayout;
use auc_domains::drone_swarm as swarm;
use auc_ipc::message::{
    Direction, MAX_KNOTS, MAX_PDPS, Preference, Reference, RequestKind, SimState,
};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::KeyCode;

fn state(episode: u32, step: u32, time: f64, observation: &[f64], applied: &[f64]) -> SimState {
    SimState::new(1, (episode, step, time), observation, (applied, applied)).unwrap()
}

fn reference(version: u64, duration: f64, means: &[f64]) -> Reference {
    let knots = 11;
    let mut r = Reference {
        run_id: 1,
        version,
        knot_len: knots as u32,
        pdp_len: means.len() as u32,
        times: [0.0; MAX_KNOTS],
        mean: [[0.0; MAX_PDPS]; MAX_KNOTS],
        var: [[0.0; MAX_PDPS]; MAX_KNOTS],
    };
    for k in 0..knots {
        let t = duration * k as f64 / (knots - 1) as f64;
        r.times[k] = t;
        for (i, m) in means.iter().enumerate() {
            r.mean[k][i] = m * (1.0 + 0.2 * (t / duration * 3.0).sin());
            r.var[k][i] = 0.01 * m * m;
        }
    }
    r
}

fn text(backend: &TestBackend) -> String {
    let buffer = backend.buffer();
    let width = buffer.area.width as usize;
    buffer
        .content()
        .chunks(width)
        .map(|row| {
            let line: String = row.iter().map(|c| c.symbol()).collect();
            line.trim_end().to_string() + "\n"
        })
        .collect()
}

fn matches_snapshot(name: &str, frame: &str) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/snapshots")
        .join(format!("{name}.txt"));
    if std::env::var_os("AUC_UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, frame).unwrap();
    }
    let expected = std::fs::read_to_string(&path).unwrap_or_else(|_| {
        panic!(
            "no snapshot {}: run with AUC_UPDATE_SNAPSHOTS=1",
            path.display()
        )
    });
    assert!(
        frame == expected,
        "{name} differs from its snapshot:\n{frame}"
    );
}

#[test]
fn the_swarm_screen_shows_drones_obstacles_goal_and_each_pdp_with_what_will_be_said() {
    let layout = SwarmLayout::default();
    let specs = swarm::specs(layout.n_drones);
    let mut view = View::new("run-42", "drone-swarm", specs, Some(layout.clone()), 30.0);
    let defaults = [1.2, 0.7, 1.0, 4.0];
    let n = layout.n_drones;
    for k in 0..200u32 {
        let t = f64::from(k) * 0.05;
        let observation: Vec<f64> = (0..n)
            .flat_map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                [
                    layout.start[0] + 0.4 * t + a.cos(),
                    layout.start[1] + a.sin(),
                    0.4,
                    0.0,
                ]
            })
            .collect();
        let applied: Vec<f64> = defaults
            .iter()
            .map(|d| d * (1.0 + 0.1 * (t / 3.0).sin()))
            .collect();
        view.see(state(2, k, t, &observation, &applied));
    }
    view.take_reference(reference(3, 30.0, &defaults));
    // T_CR more, N less, then T_CA picked.
    for code in [
        KeyCode::Down,
        KeyCode::Char('+'),
        KeyCode::Down,
        KeyCode::Down,
        KeyCode::Char('-'),
        KeyCode::Up,
        KeyCode::Up,
        KeyCode::Up,
    ] {
        assert_eq!(press(&mut view, code), Action::Nothing);
    }
    assert_eq!(
        view.preferences(),
        vec![
            (1, Preference::Direction(Direction::Increase)),
            (3, Preference::Direction(Direction::Decrease))
        ]
    );
    // The snapshot shows what is about to be said: drawn before Enter sends (and clears) it.
    view.news = "feedback 0 accepted: the learner holds 7 items".into();
    let mut terminal = Terminal::new(TestBackend::new(110, 34)).unwrap();
    terminal.draw(|f| draw(f, &view)).unwrap();
    let frame = text(terminal.backend());
    assert!(
        frame.contains("episode 2 · t = 10.0 s · reference v3 (arrived at t = 10.0 s)"),
        "{frame}"
    );
    assert!(
        frame.contains("▶ T_CA attractive centroid threshold"),
        "{frame}"
    );
    assert!(
        frame.contains("T_CR repulsive centroid threshold [+]"),
        "{frame}"
    );
    assert!(frame.contains("N local cluster size [-]"), "{frame}");
    assert!(frame.contains("o"), "drones: {frame}");
    matches_snapshot("tui-swarm", &frame);
    // Enter sends what is said, about the moment now, and clears it.
    assert_eq!(
        press(&mut view, KeyCode::Enter),
        Action::Send(
            vec![
                (1, Preference::Direction(Direction::Increase)),
                (3, Preference::Direction(Direction::Decrease))
            ],
            (2, 199.0 * 0.05)
        )
    );
    assert_eq!(view.preferences(), vec![]);
    assert_eq!(view.news, "sent feedback on T_CR, N at t = 10.0 s");
}

#[test]
fn the_walker_screen_shows_commanded_and_measured_velocity() {
    let specs = vec![auc_ipc::PdpSpec::bounded(
        "forward velocity",
        (0.0, 2.0),
        1.0,
        "m/s",
    )];
    let mut view = View::new("run-7", "walker-walk", specs, None, 25.0);
    for k in 0..600u32 {
        let t = f64::from(k) * 0.025;
        let mut s = state(0, k, t, &[0.0; 24], &[1.0 + 0.3 * (t / 2.0).sin()]);
        s.measured_pdps[0] = (1.0 + 0.3 * (t / 2.0 - 0.5).sin()) * (1.0 - (-t).exp());
        view.see(s);
    }
    view.take_reference(reference(2, 25.0, &[1.0]));
    assert_eq!(press(&mut view, KeyCode::Char('=')), Action::Nothing);
    view.paused = true;
    let mut terminal = Terminal::new(TestBackend::new(100, 24)).unwrap();
    terminal.draw(|f| draw(f, &view)).unwrap();
    let frame = text(terminal.backend());
    assert!(
        frame.contains("walker-walk · episode 0 · t = 15.0 s"),
        "{frame}"
    );
    assert!(frame.contains("PAUSED"), "{frame}");
    assert!(frame.contains("forward velocity (m/s)"), "{frame}");
    assert!(frame.contains("▶ v forward velocity [=]"), "{frame}");
    assert_eq!(press(&mut view, KeyCode::Char('q')), Action::Quit);
    matches_snapshot("tui-walker", &frame);
}

fn swarm_view() -> View {
    let layout = SwarmLayout::default();
    View::new(
        "run-1",
        "drone-swarm",
        swarm::specs(layout.n_drones),
        Some(layout),
        30.0,
    )
}

#[test]
fn each_key_does_what_the_help_line_says() {
    let mut view = swarm_view();
    // Enter before the run has said anything: no moment to speak about, nothing sent.
    assert_eq!(press(&mut view, KeyCode::Enter), Action::Nothing);
    assert!(
        view.news.contains("nothing from the run yet"),
        "{}",
        view.news
    );
    view.see(state(0, 10, 0.5, &[0.0; 4], &[1.2, 0.7, 1.0, 4.0]));
    // Enter with nothing said: a word on what to do, nothing sent.
    assert_eq!(press(&mut view, KeyCode::Enter), Action::Nothing);
    assert_eq!(view.news, "say something first: + more, - less, = keep");
    // ↑ from the first PDP wraps to the last; Tab and ↓ go down and wrap to the first.
    assert_eq!(press(&mut view, KeyCode::Up), Action::Nothing);
    assert_eq!(view.selected, 3);
    assert_eq!(press(&mut view, KeyCode::Tab), Action::Nothing);
    assert_eq!(view.selected, 0);
    assert_eq!(press(&mut view, KeyCode::Down), Action::Nothing);
    assert_eq!(view.selected, 1);
    // + - = set the selected PDP's word, the last one holds; Backspace clears it.
    press(&mut view, KeyCode::Char('+'));
    press(&mut view, KeyCode::Char('-'));
    assert_eq!(
        view.preferences(),
        vec![(1, Preference::Direction(Direction::Decrease))]
    );
    press(&mut view, KeyCode::Down);
    press(&mut view, KeyCode::Char('='));
    assert_eq!(
        view.preferences(),
        vec![
            (1, Preference::Direction(Direction::Decrease)),
            (2, Preference::Direction(Direction::Keep))
        ]
    );
    press(&mut view, KeyCode::Backspace);
    assert_eq!(
        view.preferences(),
        vec![(1, Preference::Direction(Direction::Decrease))]
    );
    // Other keys do nothing.
    let before = view.preferences();
    assert_eq!(press(&mut view, KeyCode::Char('x')), Action::Nothing);
    assert_eq!((view.preferences(), view.selected), (before, 2));
    // p asks for a pause, then for the run to go on.
    assert_eq!(
        press(&mut view, KeyCode::Char('p')),
        Action::Request(RequestKind::Pause)
    );
    assert!(view.paused);
    assert_eq!(
        press(&mut view, KeyCode::Char('p')),
        Action::Request(RequestKind::Resume)
    );
    assert!(!view.paused);
    // Enter sends, about the latest state's moment, and clears what was said.
    assert_eq!(
        press(&mut view, KeyCode::Enter),
        Action::Send(
            vec![(1, Preference::Direction(Direction::Decrease))],
            (0, 0.5)
        )
    );
    assert!(view.preferences().is_empty());
    assert_eq!(view.news, "sent feedback on T_CR at t = 0.5 s");
    // Esc quits, as q does.
    assert_eq!(press(&mut view, KeyCode::Esc), Action::Quit);
}

#[test]
fn the_news_line_says_what_the_learner_made_of_this_clients_message() {
    use auc_ipc::message::{Ack, AckStatus};
    let mut view = swarm_view();
    let ack = |source: u64, status: AckStatus| Ack {
        run_id: 1,
        source,
        sequence: 4,
        status: status as u32,
        episode: 0,
        items: 7,
        reference_version: 3,
        serial: 1,
    };
    view.hear(&ack(9, AckStatus::Accepted), 9);
    assert_eq!(view.news, "feedback 4 accepted: the learner holds 7 items");
    view.hear(&ack(9, AckStatus::RateLimited), 9);
    assert_eq!(
        view.news,
        "feedback 4 refused: over the learner's rate limit"
    );
    view.hear(&ack(9, AckStatus::Refused), 9);
    assert_eq!(view.news, "feedback 4 refused");
    // Another client's answers are not news here.
    view.hear(&ack(8, AckStatus::Accepted), 9);
    assert_eq!(view.news, "feedback 4 refused");
}

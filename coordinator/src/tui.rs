//! The preference client's terminal UI (`auc client --run RUN_ID`): the live episode — the
//! drone swarm from above (drones, obstacles, goal), or a DMC task's commanded and measured
//! velocity — beside a plot of each PDP over the episode (applied, reference mean ± 2σ), and
//! keys to pick a PDP, say more / keep / less about it (several before one message), send, and
//! pause the run. The screen says when a new reference arrives.
//!
//! The drawing is a function of a [`View`] (what the client has received), so a test can draw
//! a frame into ratatui's `TestBackend` and compare it with a snapshot.

use std::time::Duration;

use auc_dm_assets::SwarmLayout;
use auc_ipc::PdpSpec;
use auc_ipc::link::{REFERENCE, REQUEST, SIM_STATE};
use auc_ipc::message::{
    Ack, AckStatus, Direction, Feedback, Preference, Reference, Request, RequestKind, SimState,
};
use auc_ipc::sender::FeedbackSender;
use ratatui::Frame;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Circle, Points};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph};

use crate::commands::client::{short_name, source_id};
use crate::pipeline::RUN_ID;

/// At most this many states of an episode are kept for the plots.
const KEPT: usize = 2000;

/// What the client knows of the run, and what its person is about to say.
#[derive(Debug, Clone)]
pub struct View {
    /// The run id.
    pub run: String,
    /// The domain's name.
    pub domain: String,
    /// Its PDPs.
    pub specs: Vec<PdpSpec>,
    /// The swarm's layout (obstacles, goal, arena), for the drone swarm.
    pub layout: Option<SwarmLayout>,
    /// The episode's length (s).
    pub duration: f64,
    /// The latest state.
    pub state: Option<SimState>,
    /// `(time, applied, measured)` of the episode under way.
    pub history: Vec<(f64, Vec<f64>, Vec<f64>)>,
    /// The latest reference, and the episode time it arrived at.
    pub reference: Option<(Reference, f64)>,
    /// The PDP the keys act on.
    pub selected: usize,
    /// What will be said about each PDP in the next message.
    pub pending: Vec<Option<Preference>>,
    /// Whether this client asked for a pause.
    pub paused: bool,
    /// The last line of news (an acknowledgement, a refusal).
    pub news: String,
}

impl View {
    /// An empty view of `run`.
    pub fn new(
        run: &str,
        domain: &str,
        specs: Vec<PdpSpec>,
        layout: Option<SwarmLayout>,
        duration: f64,
    ) -> Self {
        let n = specs.len();
        Self {
            run: run.into(),
            domain: domain.into(),
            specs,
            layout,
            duration,
            state: None,
            history: Vec::new(),
            reference: None,
            selected: 0,
            pending: vec![None; n],
            paused: false,
            news: String::new(),
        }
    }

    /// Takes in a state.
    pub fn see(&mut self, state: SimState) {
        if self.state.is_some_and(|s| s.episode != state.episode) || state.step == 0 {
            self.history.clear();
        }
        if self.history.len() < KEPT {
            self.history.push((
                state.time,
                state.applied_pdps().to_vec(),
                state.measured_pdps().to_vec(),
            ));
        }
        self.state = Some(state);
    }

    /// Takes in a reference.
    pub fn take_reference(&mut self, reference: Reference) {
        let t = self.state.map_or(0.0, |s| s.time);
        let newer = self
            .reference
            .is_none_or(|(r, _)| reference.version > r.version);
        if newer {
            self.reference = Some((reference, t));
        }
    }

    /// What the pending choices say, by PDP index.
    pub fn preferences(&self) -> Vec<(usize, Preference)> {
        self.pending
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.map(|s| (i, s)))
            .collect()
    }

    /// Takes in the learner's answer `ack`: news when it answers this client (`source`).
    pub fn hear(&mut self, ack: &Ack, source: u64) {
        if ack.source != source {
            return;
        }
        self.news = match ack.status() {
            Ok(AckStatus::Accepted) => format!(
                "feedback {} accepted: the learner holds {} items",
                ack.sequence, ack.items
            ),
            Ok(AckStatus::RateLimited) => format!(
                "feedback {} refused: over the learner's rate limit",
                ack.sequence
            ),
            // Sent again to a restarted learner that had it from its predecessor.
            Ok(AckStatus::Duplicate) => format!("feedback {} was taken in already", ack.sequence),
            _ => format!("feedback {} refused", ack.sequence),
        };
    }
}

/// What the UI's loop is to do after a key.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing more (the view may have changed).
    Nothing,
    /// End the client.
    Quit,
    /// Send one message saying this, about this moment (episode, time).
    Send(Vec<(usize, Preference)>, (u32, f64)),
    /// Ask the coordinator to pause or resume the run.
    Request(RequestKind),
}

/// What a key does: to the view, and what the loop then does. ↑/↓ (and Tab) pick a PDP, `+`
/// `-` `=` say more, less, keep about it, Backspace clears that, Enter sends what is said (and
/// clears it), `p` pauses and resumes, `q` and Esc quit.
pub fn press(view: &mut View, code: KeyCode) -> Action {
    let n = view.specs.len();
    match code {
        KeyCode::Char('q') | KeyCode::Esc => return Action::Quit,
        KeyCode::Char('p') => {
            view.paused = !view.paused;
            return Action::Request(if view.paused {
                RequestKind::Pause
            } else {
                RequestKind::Resume
            });
        }
        KeyCode::Up => view.selected = (view.selected + n - 1) % n,
        KeyCode::Down | KeyCode::Tab => view.selected = (view.selected + 1) % n,
        KeyCode::Char('+') => {
            view.pending[view.selected] = Some(Preference::Direction(Direction::Increase))
        }
        KeyCode::Char('-') => {
            view.pending[view.selected] = Some(Preference::Direction(Direction::Decrease))
        }
        KeyCode::Char('=') => {
            view.pending[view.selected] = Some(Preference::Direction(Direction::Keep))
        }
        KeyCode::Backspace => view.pending[view.selected] = None,
        KeyCode::Enter => {
            let said = view.preferences();
            let Some(state) = view.state else {
                view.news = "nothing from the run yet: no moment to speak about".into();
                return Action::Nothing;
            };
            if said.is_empty() {
                view.news = "say something first: + more, - less, = keep".into();
                return Action::Nothing;
            }
            let names: Vec<String> = said
                .iter()
                .map(|(i, _)| short_name(&view.domain, *i))
                .collect();
            view.news = format!(
                "sent feedback on {} at t = {:.1} s",
                names.join(", "),
                state.time
            );
            view.pending = vec![None; n];
            return Action::Send(said, (state.episode, state.time));
        }
        _ => {}
    }
    Action::Nothing
}

fn said_mark(said: Option<Preference>) -> &'static str {
    match said {
        Some(Preference::Direction(Direction::Increase)) => " [+]",
        Some(Preference::Direction(Direction::Decrease)) => " [-]",
        Some(Preference::Direction(Direction::Keep)) => " [=]",
        Some(Preference::Value(_)) => " [v]",
        None => "",
    }
}

/// Draws one frame of `view`.
pub fn draw(frame: &mut Frame<'_>, view: &View) {
    let [top, middle, bottom] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(6),
        Constraint::Length(2),
    ])
    .areas(frame.area());
    let (episode, t) = view.state.map_or((0, 0.0), |s| (s.episode, s.time));
    let reference = match &view.reference {
        Some((r, at)) => format!("reference v{} (arrived at t = {at:.1} s)", r.version),
        None => "no reference yet".into(),
    };
    let title = format!(
        "auc client{} · run {} · {} · episode {episode} · t = {t:.1} s · {reference}",
        if view.paused { " · PAUSED" } else { "" },
        view.run,
        view.domain,
    );
    frame.render_widget(
        Paragraph::new(title).style(Style::new().add_modifier(Modifier::BOLD)),
        top,
    );
    let [scene, plots] =
        Layout::horizontal([Constraint::Percentage(45), Constraint::Percentage(55)]).areas(middle);
    match &view.layout {
        Some(layout) => draw_swarm(frame, scene, view, layout),
        None => draw_velocity(frame, scene, view),
    }
    let rows = Layout::vertical(vec![
        Constraint::Ratio(1, view.specs.len().max(1) as u32);
        view.specs.len()
    ])
    .split(plots);
    for (i, area) in rows.iter().enumerate() {
        draw_pdp(frame, *area, view, i);
    }
    let help = "↑/↓ pick a PDP · + more · - less · = keep · Enter send · Backspace clear · p pause/resume · q quit";
    frame.render_widget(
        Paragraph::new(vec![Line::from(help), Line::from(view.news.as_str())]),
        bottom,
    );
}

fn draw_swarm(frame: &mut Frame<'_>, area: Rect, view: &View, layout: &SwarmLayout) {
    let h = layout.arena_half_size;
    let drones: Vec<(f64, f64)> = view
        .state
        .map(|s| s.observation().chunks(4).map(|d| (d[0], d[1])).collect())
        .unwrap_or_default();
    let canvas = Canvas::default()
        .block(Block::bordered().title("swarm from above: o drones, ◯ obstacles, x goal"))
        .marker(Marker::Braille)
        .x_bounds([-h, h])
        .y_bounds([-h, h])
        .paint(move |ctx| {
            for o in &layout.obstacles {
                ctx.draw(&Circle {
                    x: o.x,
                    y: o.y,
                    radius: o.radius,
                    color: Color::Red,
                });
            }
            ctx.draw(&Circle {
                x: layout.goal[0],
                y: layout.goal[1],
                radius: layout.goal_radius,
                color: Color::Green,
            });
            ctx.print(layout.goal[0], layout.goal[1], "x");
            ctx.draw(&Points {
                coords: &drones,
                color: Color::Cyan,
            });
            for &(x, y) in &drones {
                ctx.print(x, y, "o");
            }
        });
    frame.render_widget(canvas, area);
}

fn draw_velocity(frame: &mut Frame<'_>, area: Rect, view: &View) {
    let commanded: Vec<(f64, f64)> = view
        .history
        .iter()
        .filter_map(|(t, a, _)| a.first().map(|v| (*t, *v)))
        .collect();
    let measured: Vec<(f64, f64)> = view
        .history
        .iter()
        .filter_map(|(t, _, m)| m.first().map(|v| (*t, *v)))
        .collect();
    let spec = &view.specs[0];
    let chart = Chart::new(vec![
        Dataset::default()
            .name("commanded")
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Yellow))
            .data(&commanded),
        Dataset::default()
            .name("measured")
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Gray))
            .data(&measured),
    ])
    .block(Block::bordered().title(format!("{} ({})", spec.name, spec.unit)))
    .x_axis(
        Axis::default()
            .bounds([0.0, view.duration])
            .labels(["0 s".to_string(), format!("{:.0} s", view.duration)]),
    )
    .y_axis(
        Axis::default()
            .bounds([spec.low, spec.high])
            .labels([format!("{}", spec.low), format!("{}", spec.high)]),
    );
    frame.render_widget(chart, area);
}

fn draw_pdp(frame: &mut Frame<'_>, area: Rect, view: &View, i: usize) {
    let spec = &view.specs[i];
    let applied: Vec<(f64, f64)> = view
        .history
        .iter()
        .filter_map(|(t, a, _)| a.get(i).map(|v| (*t, *v)))
        .collect();
    let (mut mean, mut low, mut high) = (Vec::new(), Vec::new(), Vec::new());
    if let Some((r, _)) = &view.reference {
        for k in 0..r.knot_len as usize {
            let (m, v) = r.knot(k);
            let t = r.times()[k];
            let sd = v[i].max(0.0).sqrt();
            mean.push((t, m[i]));
            low.push((t, m[i] - 2.0 * sd));
            high.push((t, m[i] + 2.0 * sd));
        }
    }
    let selected = i == view.selected;
    let title = format!(
        "{}{} {}{}",
        if selected { "▶ " } else { "" },
        short_name(&view.domain, i),
        spec.name,
        said_mark(view.pending[i])
    );
    let band = Style::new().fg(Color::Blue).add_modifier(Modifier::DIM);
    let chart = Chart::new(vec![
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(band)
            .data(&low),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(band)
            .data(&high),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Blue))
            .data(&mean),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Yellow))
            .data(&applied),
    ])
    .block(
        Block::bordered()
            .title(Span::styled(
                title,
                if selected {
                    Style::new().add_modifier(Modifier::BOLD)
                } else {
                    Style::new()
                },
            ))
            .border_style(if selected {
                Style::new().fg(Color::White)
            } else {
                Style::new().fg(Color::DarkGray)
            }),
    )
    .x_axis(Axis::default().bounds([0.0, view.duration]))
    .y_axis(
        Axis::default()
            .bounds([spec.low, spec.high])
            .labels([format!("{}", spec.low), format!("{}", spec.high)]),
    );
    frame.render_widget(chart, area);
}

/// Runs the UI on run `run` until the person quits or the run ends.
///
/// # Errors
/// No such run, a terminal that cannot be used, or a link failure.
pub fn run(run: &str) -> anyhow::Result<()> {
    let entry = crate::registry::find(run)?;
    let config = crate::config::AucConfig::load(Some(&entry.dir.join("config.toml")))?;
    let swarm = entry
        .domain
        .parse::<auc_sim::Domain>()
        .is_ok_and(auc_sim::Domain::is_swarm);
    let layout = swarm.then(|| config.swarm.layout.clone());
    let domain = entry.run_domain.clone();
    let mut view = View::new(
        run,
        &entry.domain,
        domain.specs.clone(),
        layout,
        domain.duration,
    );
    let link = crate::commands::client::attach(run)?;
    let states = link.inbox(&SIM_STATE)?;
    let references = link.inbox(&REFERENCE)?;
    let source = source_id();
    // What the learner has not answered is sent again should it restart.
    let mut feedback = FeedbackSender::new(&link, RUN_ID, source)?;
    let requests = link.outbox(&REQUEST)?;
    let mut looked = std::time::Instant::now();
    let mut terminal = ratatui::init();
    let outcome = (|| -> anyhow::Result<()> {
        loop {
            while let Some(s) = states.receive()? {
                view.see(s);
            }
            while let Some(r) = references.receive()? {
                view.take_reference(r);
            }
            feedback.follow(|a| view.hear(a, source))?;
            // Whether the run is still going: once a second, not every frame (it reads the
            // registry's folder).
            if looked.elapsed() > Duration::from_secs(1) {
                looked = std::time::Instant::now();
                if crate::registry::find(run).is_err() {
                    return Ok(());
                }
            }
            terminal.draw(|f| draw(f, &view))?;
            if !event::poll(Duration::from_millis(50))? {
                continue;
            }
            let Event::Key(k) = event::read()? else {
                continue;
            };
            if k.kind != KeyEventKind::Press {
                continue;
            }
            match press(&mut view, k.code) {
                Action::Quit => return Ok(()),
                Action::Request(kind) => {
                    requests.send(Request::new(RUN_ID, source, kind))?;
                }
                Action::Send(said, moment) => {
                    feedback.send(Feedback::new(RUN_ID, feedback.next(), moment, &said)?)?;
                }
                Action::Nothing => {}
            }
        }
    })();
    ratatui::restore();
    outcome
}

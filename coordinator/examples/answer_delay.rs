//! How late a DMC domain's user sees what the reference asked for: the measurement behind
//! `auc_domains::dmc::ANSWER_DELAY`.
//!
//! For each user, one episode flown with the user's target itself as the reference (the
//! evaluation's oracle); the velocity as the user perceives it is compared with the target
//! shifted by 0, 0.125, .. 2 s, and the shift that fits best is that user's delay. Beside it,
//! the share of the judged moments at which the perceived PDPs lie outside the user's "keep"
//! band of the target (`[user] tolerance` of each range): how often a truthful user asks for a
//! change while the reference is its target itself — answers about tracking alone.
//!
//! ```sh
//! cargo run --release -p auc-coordinator --example answer_delay -- walker-walk 1000 4
//! ```
//! (domain, first seed, users; from the repository's root, which holds `policies/`.)

use std::cell::RefCell;
use std::rc::Rc;

use anyhow::Context as _;
use auc_coordinator::AucConfig;
use auc_coordinator::pipeline::{self, KNOTS, OracleNode, RUN_ID, Setup};
use auc_ipc::link::{CONTROL, Inbox, Link, SIM_STATE, Service, local};
use auc_ipc::message::{Control, SimState};
use auc_ipc::node::{NodeError, PipelineNode, Progress, run_round_robin, stop_requested};
use auc_users::node::Perception;

/// Each state's time and PDPs.
type Seen = Vec<(f64, Vec<f64>)>;

/// Records each state's time and measured PDPs.
struct Recorder<S: Service> {
    states: Inbox<S, SimState>,
    control: Inbox<S, Control>,
    seen: Rc<RefCell<Seen>>,
}

impl<S: Service> PipelineNode for Recorder<S> {
    fn name(&self) -> &str {
        "recorder"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let (mut worked, stop) =
            stop_requested(&self.control, RUN_ID).map_err(NodeError::of("recorder"))?;
        if stop {
            return Ok(Progress::Finished);
        }
        while let Some(state) = self.states.receive().map_err(NodeError::of("recorder"))? {
            worked = true;
            if state.done == 0 {
                let measured = state.measured_pdps().to_vec();
                self.seen.borrow_mut().push((state.time, measured));
            }
        }
        Ok(if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }
}

/// The oracle's episode of `setup`: each state's time and perceived PDPs.
fn oracle_episode(config: &AucConfig, setup: &Setup) -> anyhow::Result<Seen> {
    let name = format!("answer-delay-{}-{}", std::process::id(), setup.seed);
    let link = Link::<local::Service>::join(&name, "example")?;
    let mut sim = pipeline::sim_node(config, setup, &link)?;
    let mut controller = pipeline::controller_node(config, setup, &link)?;
    let mut driver = pipeline::driver(setup, 1, Vec::new(), &link, None)?;
    let domain = setup.domain();
    let mut oracle = OracleNode::new(&setup.target, (RUN_ID, &domain), KNOTS, &link)?;
    let seen = Rc::new(RefCell::new(Vec::new()));
    let mut recorder = Recorder {
        states: link.inbox(&SIM_STATE)?,
        control: link.inbox(&CONTROL)?,
        seen: Rc::clone(&seen),
    };
    let mut nodes: Vec<&mut dyn PipelineNode> = vec![
        &mut driver,
        &mut sim,
        &mut controller,
        &mut oracle,
        &mut recorder,
    ];
    run_round_robin(&mut nodes)?;
    let mut perception = Perception::default();
    let perceived = seen
        .borrow()
        .iter()
        .map(|(t, measured)| (*t, perception.see(*t, measured)))
        .collect();
    Ok(perceived)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [domain, first, users] = args.as_slice() else {
        anyhow::bail!("usage: answer_delay DOMAIN FIRST_SEED USERS");
    };
    let first: u64 = first.parse().context("FIRST_SEED")?;
    let users: u64 = users.parse().context("USERS")?;
    let config = AucConfig::load(None)?;
    let mut delays = Vec::new();
    for seed in first..first + users {
        let setup = Setup::new(&config, domain, seed, std::path::Path::new("policies"))?;
        let perceived = oracle_episode(&config, &setup)?;
        let judged: Vec<&(f64, Vec<f64>)> = perceived
            .iter()
            .filter(|(t, _)| *t >= setup.settle)
            .collect();
        // The target `shift` seconds earlier against what was perceived.
        let error = |shift: f64| {
            let (times, values): (Vec<f64>, Vec<Vec<f64>>) = judged
                .iter()
                .filter(|(t, _)| *t - shift >= setup.settle)
                .map(|(t, p)| (*t - shift, p.clone()))
                .unzip();
            setup.target.error(&times, &values)
        };
        let (best, at) = (0..=16)
            .map(|k| f64::from(k) * 0.125)
            .map(|shift| (shift, error(shift)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .context("no shift")?;
        let band = config.user.tolerance;
        let outside = judged
            .iter()
            .filter(|(t, p)| {
                let target = setup.target.at(*t);
                setup
                    .spec
                    .pdps
                    .iter()
                    .zip(p.iter().zip(&target))
                    .any(|(spec, (p, g))| (p - g).abs() > band * (spec.high - spec.low))
            })
            .count();
        println!(
            "{domain} user {seed}: perceived against the target {:.4}; {best:.3} s later {at:.4}; \
             outside the keep band at {:.0} % of the judged moments",
            error(0.0),
            100.0 * outside as f64 / judged.len().max(1) as f64
        );
        delays.push(best);
    }
    delays.sort_by(f64::total_cmp);
    if let Some(median) = auc_eval::protocol::median(&delays) {
        println!(
            "{domain}: median delay {median:.3} s over {} users",
            delays.len()
        );
    }
    Ok(())
}

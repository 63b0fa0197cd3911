//! `auc client --run RUN_ID`: a person's preference client on a running pipeline. With
//! `--send 't=4.2 T_CA=+ T_OR=-'` it sends one feedback message and prints the learner's
//! acknowledgement (and with `--follow` the next reference's value of each PDP it named);
//! without, the terminal UI ([`crate::tui`]).

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use auc_ipc::PdpSpec;
use auc_ipc::link::{
    ACK, CONTROL, FEEDBACK, Inbox, Link, REFERENCE, REQUEST, SIM_STATE, Service, ipc,
};
use auc_ipc::message::{
    AckStatus, ControlKind, Direction, Feedback, Preference, Reference, Request, RequestKind,
    RunDomain, SimState,
};

use crate::pipeline::RUN_ID;

/// How long the client waits for the pipeline to answer.
const PATIENCE: Duration = Duration::from_secs(60);
/// How often it looks again while it waits.
const POLL: Duration = Duration::from_millis(5);

/// PDP `index`'s short name on the command line, as domain `domain` says it (the swarm's
/// `T_CA`, `T_CR`, `T_OR`, `N` (cluster size), a DMC task's `v`), or else its index; the index
/// always works too.
pub fn short_name(domain: &str, index: usize) -> String {
    domain
        .parse::<auc_sim::Domain>()
        .ok()
        .and_then(|d| d.symbol(index))
        .map_or_else(|| index.to_string(), str::to_string)
}

/// What `--send` says: an optional time and, per PDP named, what about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Spoken {
    /// `t=…` (s), if given.
    pub time: Option<f64>,
    /// `(PDP index, what)`.
    pub pdps: Vec<(usize, Preference)>,
}

/// Parses `t=4.2 T_CA=+ T_OR=- 2=0.8`: `+` more, `-` less, `=` keep, a number that value.
///
/// # Errors
/// A token that is not `NAME=WHAT`, an unknown PDP (the message lists the names), a PDP named
/// twice, a value that is not a finite number, or nothing named.
pub fn parse(text: &str, domain: &str, specs: &[PdpSpec]) -> anyhow::Result<Spoken> {
    let names: Vec<String> = (0..specs.len()).map(|i| short_name(domain, i)).collect();
    let mut out = Spoken {
        time: None,
        pdps: Vec::new(),
    };
    for token in text.split_whitespace() {
        let Some((name, what)) = token.split_once('=') else {
            bail!("{token:?}: expected NAME=WHAT (t=4.2, T_CA=+, T_OR=-, N==, v=1.2)");
        };
        if name == "t" {
            let t: f64 = what
                .parse()
                .ok()
                .filter(|t: &f64| t.is_finite())
                .with_context(|| format!("{token:?}: t must be a finite number of seconds"))?;
            out.time = Some(t);
            continue;
        }
        let index = names
            .iter()
            .position(|n| n == name)
            .or_else(|| name.parse::<usize>().ok().filter(|&i| i < specs.len()))
            .with_context(|| {
                format!(
                    "{name:?} is not a PDP of this run (its PDPs: {})",
                    names.join(", ")
                )
            })?;
        if out.pdps.iter().any(|(i, _)| *i == index) {
            bail!("{name} is named twice");
        }
        let said = match what {
            "+" => Preference::Direction(Direction::Increase),
            "-" => Preference::Direction(Direction::Decrease),
            "=" => Preference::Direction(Direction::Keep),
            value => Preference::Value(
                value
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .with_context(|| format!("{token:?}: say +, - or = or give a finite number"))?,
            ),
        };
        out.pdps.push((index, said));
    }
    if out.pdps.is_empty() {
        bail!("name at least one PDP (its PDPs: {})", names.join(", "));
    }
    Ok(out)
}

/// A client's node on a run. When it goes, a run that has ended meanwhile loses the last of its
/// shared memory with it (the coordinator leaves that to the clients still attached at its end).
pub struct Attached {
    link: std::mem::ManuallyDrop<Link<ipc::Service>>,
    run: String,
}

impl std::ops::Deref for Attached {
    type Target = Link<ipc::Service>;

    fn deref(&self) -> &Self::Target {
        &self.link
    }
}

impl Drop for Attached {
    fn drop(&mut self) {
        // SAFETY: the link is not used again.
        unsafe { std::mem::ManuallyDrop::drop(&mut self.link) };
        if crate::registry::find(&self.run).is_err() {
            // SAFETY: the run has left the registry, so no client joins it any more; the nodes
            // that remain are counted, and while any does nothing is removed.
            let _ =
                unsafe { auc_ipc::link::remove_unused_run_leftovers::<ipc::Service>(&self.run) };
        }
    }
}

/// Joins run `run` as a client. Declare the returned node before its ports: they must go first.
///
/// # Errors
/// A bad run name, or a node iceoryx2 cannot create.
pub fn attach(run: &str) -> anyhow::Result<Attached> {
    Ok(Attached {
        link: std::mem::ManuallyDrop::new(Link::<ipc::Service>::join(run, "client")?),
        run: run.into(),
    })
}

/// The client's id as a feedback source: one per process.
pub fn source_id() -> u64 {
    1_000_000 + u64::from(std::process::id())
}

/// Waits for the first `T` on `inbox` that `wanted` accepts, for at most `PATIENCE`.
fn wait_for<S: Service, T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static>(
    (inbox, run): (&Inbox<S, T>, &str),
    what: &str,
    mut wanted: impl FnMut(&T) -> bool,
) -> anyhow::Result<T> {
    let started = Instant::now();
    let mut looked = started;
    loop {
        while let Some(x) = inbox.receive()? {
            if wanted(&x) {
                return Ok(x);
            }
        }
        if started.elapsed() > PATIENCE {
            bail!(
                "no {what} within {} s: is the run still going?",
                PATIENCE.as_secs()
            );
        }
        // A run that has ended says so, rather than the client waiting out its patience.
        if looked.elapsed() > Duration::from_secs(1) {
            looked = Instant::now();
            if crate::registry::find(run).is_err() {
                bail!("run {run} ended before its {what} came");
            }
        }
        std::thread::sleep(POLL);
    }
}

/// Sends one feedback message (`--send`), prints the acknowledgement and, with `follow`, the
/// next reference's value of each PDP named at the item's time and how long after sending it came.
///
/// # Errors
/// No such run, a message that does not parse or that the learner refuses, or no answer.
pub fn send(
    run: &str,
    text: &str,
    follow: bool,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let entry = crate::registry::find(run)?;
    let domain: RunDomain = entry.run_domain.clone();
    let said = parse(text, &entry.domain, &domain.specs)?;
    let link = attach(run)?;
    let acks = link.inbox(&ACK)?;
    let references = link.inbox(&REFERENCE)?;
    let states = link.inbox(&SIM_STATE)?;
    let feedback = link.outbox(&FEEDBACK)?;
    let state: SimState = wait_for((&states, run), "simulator state", |_| true)?;
    let time = said.time.unwrap_or(state.time);
    let message = Feedback::new(RUN_ID, (source_id(), 0), (state.episode, time), &said.pdps)?;
    message
        .validate(&domain.expect(RUN_ID))
        .with_context(|| format!("{text:?} cannot be sent"))?;
    // The learner's latest reference reaches a new subscriber when it next publishes or looks
    // for late joiners (it does when idle).
    let mut before: Reference = wait_for((&references, run), "reference", |_| true)?;
    while let Some(r) = references.receive()? {
        before = r;
    }
    let sent = Instant::now();
    feedback.send(message)?;
    // The learner numbers its answers: a jump means this client's queue lost some (a flood of
    // other answers), which a missing answer is then put down to.
    let (mut last, mut lost) = (None::<u64>, 0);
    let ack = wait_for((&acks, run), "acknowledgement", |a| {
        if let Some(l) = last
            && a.serial > l + 1
        {
            lost += a.serial - l - 1;
        }
        last = Some(a.serial);
        a.source == message.source && a.sequence == message.sequence
    })
    .map_err(|e| match lost {
        0 => e,
        n => e.context(format!(
            "{n} of the learner's answers were overwritten before this client read them (its \
             queue holds {}): this message's may have been one",
            ACK.buffer
        )),
    })?;
    let names: Vec<String> = said
        .pdps
        .iter()
        .map(|(i, _)| short_name(&entry.domain, *i))
        .collect();
    match ack.status()? {
        AckStatus::Accepted => writeln!(
            out,
            "accepted: feedback on {} at t = {time:.2} s of episode {}; the learner holds {} \
             items; reference v{} takes it in",
            names.join(", "),
            state.episode,
            ack.items,
            ack.reference_version
        )?,
        AckStatus::Refused | AckStatus::EpisodeEnd | AckStatus::Duplicate => {
            bail!("the learner refused the feedback")
        }
        AckStatus::RateLimited => bail!(
            "the learner refused the feedback: over its rate limit (the [learner] settings \
             feedback_burst and feedback_rate per client, feedback_burst_all and \
             feedback_rate_all over every client, in items and items per second of episode \
             time)"
        ),
    }
    if follow {
        let next = wait_for((&references, run), "the reference that takes it in", |r| {
            r.version >= ack.reference_version
        })?;
        let waited = sent.elapsed();
        for ((i, _), name) in said.pdps.iter().zip(&names) {
            let was = before.mean_at(time, *i);
            writeln!(
                out,
                "{name} at t = {time:.2} s: {was:.4} → {:.4} (reference v{})",
                next.mean_at(time, *i),
                next.version
            )?;
        }
        // What a person waits for: from sending to the new reference's arrival (to within
        // the client's polling interval).
        writeln!(
            out,
            "reference v{} arrived {:.0} ms after the feedback was sent",
            next.version,
            waited.as_secs_f64() * 1e3
        )?;
    }
    Ok(())
}

/// Prints where the run is: its episode and time, and the latest reference's version.
///
/// # Errors
/// No such run, or no state within the patience.
pub fn status(run: &str, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    crate::registry::find(run)?;
    let link = attach(run)?;
    let states = link.inbox(&SIM_STATE)?;
    let mut state: SimState = wait_for((&states, run), "simulator state", |_| true)?;
    while let Some(s) = states.receive()? {
        state = s;
    }
    writeln!(
        out,
        "run {run}: episode {} step {} t = {:.3} s",
        state.episode, state.step, state.time
    )?;
    Ok(())
}

/// Asks the coordinator to pause or resume the run.
///
/// # Errors
/// No such run, or a failed send.
pub fn request(run: &str, kind: RequestKind) -> anyhow::Result<()> {
    crate::registry::find(run)?;
    let link = attach(run)?;
    let requests = link.outbox(&REQUEST)?;
    let control = link.inbox(&CONTROL)?;
    let wanted = match kind {
        RequestKind::Pause => ControlKind::Pause,
        RequestKind::Resume => ControlKind::Resume,
    };
    // A sample lives in its publisher's memory: the client stays until the coordinator has
    // passed the request on, and asks again every half second until then (a request is
    // idempotent; one was seen to go unanswered on a loaded machine).
    let started = Instant::now();
    loop {
        requests.send(Request::new(RUN_ID, source_id(), kind))?;
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_millis(500) {
            while let Some(c) = control.receive()? {
                if c.validate(RUN_ID) == Ok(wanted) {
                    return Ok(());
                }
            }
            std::thread::sleep(POLL);
        }
        if started.elapsed() > PATIENCE {
            bail!(
                "no word from the coordinator within {} s",
                PATIENCE.as_secs()
            );
        }
        if crate::registry::find(run).is_err() {
            bail!("run {run} ended before the coordinator passed the request on");
        }
    }
}

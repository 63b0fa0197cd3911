//! Measuring what the pipeline and the baselines do.
//!
//! * [`episode`]: one episode's figures state by state — return, steps, collisions and
//!   clearances — and the PDP error against the user's target over what the user judges
//!   ([`episode::Judge`]).
//! * [`report`]: a run's `results.json` figures and its `report.md`, with [`plot`]'s SVG plot of
//!   each PDP over the last episode.
//! * [`swarm`]: swarm episodes flown on PDPs chosen by whoever flies them (the safety model,
//!   fixed defaults), and the safety model beside the defaults over the same seeds.
//! * [`protocol`]: Tables 5.1/5.2's rules — the tolerance, the reached rule, the biased teacher's
//!   weight, a cell's figures over its users.
//! * [`table`]: a table of the evaluation as files (JSON, Markdown beside the thesis, CSV) and
//!   the mean curve over a cell's users.
//! * [`bench`]: the learner's and the agent's benchmark harnesses.
//! * [`plants`]: the simulator's environments as the controller's plants (a DMC task under a
//!   velocity policy, the swarm under the safety task), measured and trained on.

pub mod bench;
pub mod episode;
pub mod plants;
pub mod plot;
pub mod protocol;
pub mod report;
pub mod swarm;
pub mod table;

pub use episode::{EpisodeRecord, EpisodeResult, Judge, Shown};
pub use report::{Refusals, RunResults};

//! What a node is besides its [`step`](crate::node::PipelineNode::step): its ports, and the
//! count of what it refused carried across restarts.
//!
//! * [`Ports`] opens a node's topics on a [`Link`]: every inbox it wakes for brings its
//!   wake-up, and every failure names the node. A node keeps the [`Wakeups`] for
//!   [`crate::node::run_process`] to sleep on.
//! * [`RefusalFile`] keeps a node's refusal count in a file as it changes, counted on from what a
//!   predecessor that died left there, so a restart loses none of the run's refusals; the
//!   coordinator sums the counts by node name ([`Refused`]).

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::path::{Path, PathBuf};

use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::Service;

use crate::link::{Inbox, Link, LinkError, Outbox, Topic, Wakeup};
use crate::node::{NodeError, PipelineNode, Progress};
use crate::sender::FeedbackSender;

/// Opens a node's topics, naming the node in every failure.
pub struct Ports<'a, S: Service> {
    link: &'a Link<S>,
    node: &'static str,
    wakeups: Vec<Wakeup<S>>,
}

impl<S: Service> Debug for Ports<'_, S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ports")
            .field("node", &self.node)
            .field("wakeups", &self.wakeups.len())
            .finish_non_exhaustive()
    }
}

impl<'a, S: Service> Ports<'a, S> {
    /// The ports of node `node` on `link`.
    pub fn new(link: &'a Link<S>, node: &'static str) -> Self {
        Self {
            link,
            node,
            wakeups: Vec::new(),
        }
    }

    /// The node's error for a link failure.
    pub fn error(&self, e: LinkError) -> NodeError {
        NodeError::new(self.node, e)
    }

    /// An inbox on `topic` whose messages wake the node.
    ///
    /// # Errors
    /// A topic that cannot be opened, naming the node.
    pub fn inbox<T: Debug + ZeroCopySend + Copy + 'static>(
        &mut self,
        topic: &Topic<T>,
    ) -> Result<Inbox<S, T>, NodeError> {
        let inbox = self.link.inbox(topic).map_err(|e| self.error(e))?;
        self.wakeups
            .push(self.link.wakeup(topic).map_err(|e| self.error(e))?);
        Ok(inbox)
    }

    /// An outbox on `topic`.
    ///
    /// # Errors
    /// A topic that cannot be opened, naming the node.
    pub fn outbox<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Outbox<S, T>, NodeError> {
        self.link.outbox(topic).map_err(|e| self.error(e))
    }

    /// A feedback source `source` of run `run_id` ([`FeedbackSender`]); the learner's
    /// answers and greetings it follows do not wake the node (it looks at them in its step).
    ///
    /// # Errors
    /// A topic that cannot be opened, naming the node.
    pub fn feedback_sender(
        &self,
        run_id: u64,
        source: u64,
    ) -> Result<FeedbackSender<S>, NodeError> {
        FeedbackSender::new(self.link, run_id, source).map_err(|e| self.error(e))
    }

    /// The wake-ups of the inboxes opened, in the order they were.
    pub fn wakeups(self) -> Wakeups<S> {
        Wakeups(self.wakeups)
    }
}

/// A node's wake-ups, held until its driver takes them to sleep on.
#[derive(Debug)]
pub struct Wakeups<S: Service>(Vec<Wakeup<S>>);

impl<S: Service> Wakeups<S> {
    /// Takes the wake-ups out (none are left), for [`crate::node::run_process`] to sleep on
    /// while it steps the node.
    pub fn take(&mut self) -> Vec<Wakeup<S>> {
        std::mem::take(&mut self.0)
    }

    /// Adds the wake-ups of ports a node opened later (an optional part's).
    pub fn extend(&mut self, more: Wakeups<S>) {
        self.0.extend(more.0);
    }
}

/// What a run's nodes refused, by node name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Refused(BTreeMap<String, u64>);

impl Refused {
    /// Each node's [`PipelineNode::refused`], summed by name.
    pub fn of(nodes: &[&mut dyn PipelineNode]) -> Self {
        let mut refused = Self::default();
        for node in nodes {
            refused.add(node.name(), node.refused());
        }
        refused
    }

    /// Counts `count` more refusals of node `node`.
    pub fn add(&mut self, node: &str, count: u64) {
        *self.0.entry(node.to_string()).or_default() += count;
    }

    /// What node `node` refused (0 for a node not counted).
    pub fn by(&self, node: &str) -> u64 {
        self.0.get(node).copied().unwrap_or(0)
    }
}

/// The count a [`RefusalFile`] left in `file`; `None` where there is no file.
///
/// # Errors
/// A file that cannot be read, or holds no count.
pub fn read_count(file: &Path) -> std::io::Result<Option<u64>> {
    match std::fs::read_to_string(file) {
        Ok(text) => text.trim().parse().map(Some).map_err(|e| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("it holds no count ({e})"),
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e),
    }
}

/// A node whose refusal count ([`PipelineNode::refused`]) is kept in a file as it changes,
/// counted on from what a predecessor that died left there.
#[derive(Debug)]
pub struct RefusalFile<'a, N> {
    node: &'a mut N,
    /// What the file said when this process started.
    base: u64,
    written: u64,
    file: PathBuf,
}

impl<'a, N: PipelineNode> RefusalFile<'a, N> {
    /// `node`, counting on from `file` (0 where it does not exist); writes the file at once.
    ///
    /// # Errors
    /// A file that cannot be read, holds no count, or cannot be written, naming it.
    pub fn new(node: &'a mut N, file: PathBuf) -> Result<Self, NodeError> {
        let fail = |what: &str, e: &dyn std::fmt::Display| {
            NodeError::new(node.name(), format!("{what} {}: {e}", file.display()))
        };
        let base = read_count(&file)
            .map_err(|e| fail("reading", &e))?
            .unwrap_or(0);
        if let Some(folder) = file.parent() {
            std::fs::create_dir_all(folder).map_err(|e| fail("creating the folder of", &e))?;
        }
        let mut counted = Self {
            node,
            base,
            written: base,
            file,
        };
        counted.write()?;
        Ok(counted)
    }

    /// Writes the count where it changed (or the file is gone).
    ///
    /// # Errors
    /// A file that cannot be written, naming it.
    pub fn write(&mut self) -> Result<(), NodeError> {
        let now = self.base + self.node.refused();
        if now != self.written || !self.file.exists() {
            std::fs::write(&self.file, now.to_string()).map_err(|e| {
                NodeError::new(
                    self.node.name(),
                    format!("writing {}: {e}", self.file.display()),
                )
            })?;
            self.written = now;
        }
        Ok(())
    }
}

impl<N: PipelineNode> PipelineNode for RefusalFile<'_, N> {
    fn name(&self) -> &str {
        self.node.name()
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let progress = self.node.step()?;
        self.write()?;
        Ok(progress)
    }

    fn refused(&self) -> u64 {
        self.base + self.node.refused()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A node that refuses one message a step.
    #[derive(Debug)]
    struct Refusing(u64, &'static str);

    impl PipelineNode for Refusing {
        fn name(&self) -> &str {
            self.1
        }

        fn step(&mut self) -> Result<Progress, NodeError> {
            self.0 += 1;
            Ok(Progress::Worked)
        }

        fn refused(&self) -> u64 {
            self.0
        }
    }

    #[test]
    fn a_restarted_node_counts_on_from_the_file_its_predecessor_left() {
        let dir = std::env::temp_dir().join(format!("auc-refusals-{}", std::process::id()));
        let file = dir.join("nodes").join("sim.refused");
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(read_count(&file).unwrap(), None);
        let mut first = Refusing(0, "sim");
        let mut counted = RefusalFile::new(&mut first, file.clone()).unwrap();
        // Written at once, before any step.
        assert_eq!(read_count(&file).unwrap(), Some(0));
        for _ in 0..3 {
            counted.step().unwrap();
        }
        assert_eq!(read_count(&file).unwrap(), Some(3));
        // The process dies; its successor starts from nothing and counts on.
        let mut second = Refusing(0, "sim");
        let mut counted = RefusalFile::new(&mut second, file.clone()).unwrap();
        counted.step().unwrap();
        assert_eq!(counted.refused(), 4);
        assert_eq!(read_count(&file).unwrap(), Some(4));
        // A file that holds no count is an error naming the node and the file.
        std::fs::write(&file, "four").unwrap();
        let mut third = Refusing(0, "sim");
        let e = RefusalFile::new(&mut third, file.clone()).unwrap_err();
        assert_eq!(e.node, "sim");
        assert!(
            e.message.contains("sim.refused") && e.message.contains("no count"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn refusals_are_summed_by_node_name() {
        let (mut a, mut b, mut c) = (Refusing(2, "user"), Refusing(5, "sim"), Refusing(1, "user"));
        let nodes: Vec<&mut dyn PipelineNode> = vec![&mut a, &mut b, &mut c];
        let refused = Refused::of(&nodes);
        assert_eq!((refused.by("user"), refused.by("sim")), (3, 5));
        assert_eq!(refused.by("controller"), 0);
    }
}

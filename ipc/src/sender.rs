//! A source of feedback that loses nothing to a learner's restart: it numbers its messages,
//! keeps each until the learner has answered it, and sends again what is unanswered when a
//! (restarted) learner greets the run. The simulated user and the terminal client both send
//! through one.

use iceoryx2::service::Service;

use crate::link::{ACK, FEEDBACK, HELLO, Inbox, Link, LinkError, Outbox};
use crate::message::{Ack, Feedback, Hello, Role};

/// One source's feedback outbox, with what the learner has not answered yet.
pub struct FeedbackSender<S: Service> {
    feedback: Outbox<S, Feedback>,
    acks: Inbox<S, Ack>,
    hellos: Inbox<S, Hello>,
    run_id: u64,
    source: u64,
    /// The next sequence number of each source this sender speaks for (its own first).
    sequences: std::collections::BTreeMap<u64, u64>,
    /// Sent and not answered, in the order sent.
    unanswered: Vec<Feedback>,
}

impl<S: Service> std::fmt::Debug for FeedbackSender<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeedbackSender")
            .field("run_id", &self.run_id)
            .field("source", &self.source)
            .field("sequences", &self.sequences)
            .field("unanswered", &self.unanswered.len())
            .finish_non_exhaustive()
    }
}

impl<S: Service> FeedbackSender<S> {
    /// Source `source`'s sender on `link`, for run `run_id`; its first message has sequence 0.
    ///
    /// # Errors
    /// [`LinkError`] opening the feedback, ack or greeting topic.
    pub fn new(link: &Link<S>, run_id: u64, source: u64) -> Result<Self, LinkError> {
        Ok(Self {
            feedback: link.outbox(&FEEDBACK)?,
            acks: link.inbox(&ACK)?,
            hellos: link.inbox(&HELLO)?,
            run_id,
            source,
            sequences: [(source, 0)].into(),
            unanswered: Vec::new(),
        })
    }

    /// The source and the sequence number the next message must carry.
    pub fn next(&self) -> (u64, u64) {
        (self.source, self.sequences[&self.source])
    }

    /// Speaks for `source` too (one sender for the browsers of a web client, each a source of
    /// its own with its own rate limit), and returns the source and the sequence number its next
    /// message must carry (0 for a new one).
    pub fn add_source(&mut self, source: u64) -> (u64, u64) {
        (source, *self.sequences.entry(source).or_insert(0))
    }

    /// The sequence number `source`'s next message must carry, if this sender speaks for it.
    pub fn next_of(&self, source: u64) -> Option<(u64, u64)> {
        self.sequences.get(&source).map(|&q| (source, q))
    }

    /// Sends `message`, made with [`Self::next`], and keeps it until it is answered.
    ///
    /// # Errors
    /// [`LinkError`] for a message of another run, source or sequence (nothing is sent); a
    /// transport failure.
    pub fn send(&mut self, message: Feedback) -> Result<(), LinkError> {
        let expected = self.sequences.get(&message.source).copied();
        if message.run_id != self.run_id || expected != Some(message.sequence) {
            return Err(LinkError {
                action: "sending feedback".into(),
                reason: format!(
                    "feedback of run {}, source {}, sequence {} sent as run {}'s source {}, \
                 sequence {}",
                    message.run_id,
                    message.source,
                    message.sequence,
                    self.run_id,
                    message.source,
                    expected.map_or_else(
                        || "none (not a source of this sender)".into(),
                        |q| q.to_string()
                    )
                ),
            });
        }
        self.feedback.send(message)?;
        self.unanswered.push(message);
        if let Some(q) = self.sequences.get_mut(&message.source) {
            *q += 1;
        }
        Ok(())
    }

    /// Takes in the learner's answers (each handed to `heard`, whoever it answers) and, when a
    /// learner has greeted the run since, sends again what is still unanswered. Returns whether
    /// anything arrived.
    ///
    /// # Errors
    /// A transport failure.
    pub fn follow(&mut self, mut heard: impl FnMut(&Ack)) -> Result<bool, LinkError> {
        let mut arrived = false;
        while let Some(ack) = self.acks.receive()? {
            arrived = true;
            if self.sequences.contains_key(&ack.source) && ack.run_id == self.run_id {
                self.unanswered
                    .retain(|f| (f.source, f.sequence) != (ack.source, ack.sequence));
            }
            heard(&ack);
        }
        let mut greeted = false;
        while let Some(hello) = self.hellos.receive()? {
            arrived = true;
            greeted |= hello.validate(self.run_id) == Ok(Role::Learner);
        }
        if greeted {
            for f in &self.unanswered {
                self.feedback.send(*f)?;
            }
        }
        Ok(arrived)
    }

    /// What has been sent and not answered, in the order sent.
    pub fn unanswered(&self) -> &[Feedback] {
        &self.unanswered
    }
}

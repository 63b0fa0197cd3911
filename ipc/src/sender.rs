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
    sequence: u64,
    /// Sent and not answered, in the order sent.
    unanswered: Vec<Feedback>,
}

impl<S: Service> std::fmt::Debug for FeedbackSender<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeedbackSender")
            .field("run_id", &self.run_id)
            .field("source", &self.source)
            .field("sequence", &self.sequence)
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
            sequence: 0,
            unanswered: Vec::new(),
        })
    }

    /// The source and the sequence number the next message must carry.
    pub fn next(&self) -> (u64, u64) {
        (self.source, self.sequence)
    }

    /// Sends `message`, made with [`Self::next`], and keeps it until it is answered.
    ///
    /// # Errors
    /// [`LinkError`] for a message of another run, source or sequence (nothing is sent); a
    /// transport failure.
    pub fn send(&mut self, message: Feedback) -> Result<(), LinkError> {
        if (message.run_id, message.source, message.sequence)
            != (self.run_id, self.source, self.sequence)
        {
            return Err(LinkError {
                action: "sending feedback".into(),
                reason: format!(
                    "feedback of run {}, source {}, sequence {} sent as run {}'s source {}, \
                 sequence {}",
                    message.run_id,
                    message.source,
                    message.sequence,
                    self.run_id,
                    self.source,
                    self.sequence
                ),
            });
        }
        self.feedback.send(message)?;
        self.unanswered.push(message);
        self.sequence += 1;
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
            if ack.source == self.source && ack.run_id == self.run_id {
                self.unanswered.retain(|f| f.sequence != ack.sequence);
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

//! The transport: iceoryx2 publish-subscribe topics, each with an event service beside it so a
//! receiver sleeps in a WaitSet until something arrives (no busy loops). Every service of a run
//! lives under the run's own config prefix, so concurrent runs and tests never see each other.
//!
//! Receiving is split in two: an [`Inbox`] takes the samples, a [`Wakeup`] is woken when one is
//! sent — so a node's driver can sleep on the topics while the node is busy.
//!
//! Nodes are generic over iceoryx2's [`Service`]: `ipc::Service` between processes,
//! `local::Service` inside one (`auc single`); nothing else differs. Shared memory stays
//! owner-only, iceoryx2's default (its `dev_permissions` feature is never enabled).

use std::fmt::Debug;
use std::marker::PhantomData;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections as _;
use iceoryx2::prelude::{
    FileName, Node, NodeBuilder, NodeName, SemanticString as _, ServiceName, ZeroCopySend,
};
pub use iceoryx2::prelude::{ipc, local};
pub use iceoryx2::service::Service;

use crate::message::{
    Ack, Command, Control, Feedback, Hello, Poses, Reference, Request, Safe, SimState, Tally,
};

/// A transport failure: what was being done and iceoryx2's reason.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{action}: {reason}")]
pub struct LinkError {
    /// What was being done (`opening topic auc/sim-state`).
    pub action: String,
    /// Why it failed.
    pub reason: String,
}

fn link_error(action: impl Into<String>) -> impl FnOnce(&dyn Debug) -> LinkError {
    let action = action.into();
    move |reason| LinkError {
        action,
        reason: format!("{reason:?}"),
    }
}

/// One topic: its service name and the settings every participant opens it with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic<T> {
    /// The service name (under the run's prefix).
    pub name: &'static str,
    /// Samples a late subscriber receives on connecting.
    pub history: usize,
    /// Samples a subscriber holds before the oldest is overwritten.
    pub buffer: usize,
    /// Publishers at most.
    pub max_publishers: usize,
    /// Subscribers at most.
    pub max_subscribers: usize,
    payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    const fn new(name: &'static str, history: usize, buffer: usize, publishers: usize) -> Self {
        Self {
            name,
            history,
            buffer,
            max_publishers: publishers,
            max_subscribers: 16,
            payload: PhantomData,
        }
    }
}

/// Sets how much iceoryx2 itself reports (on standard error, in its own format): its errors,
/// and with `verbose` its warnings too (such as that no iceoryx2 config file was found: the
/// runs set their own configuration). `IOX2_LOG_LEVEL` in the environment wins.
pub fn route_iceoryx2_log(verbose: bool) {
    use iceoryx2::prelude::{LogLevel, set_log_level_from_env_or};
    set_log_level_from_env_or(if verbose {
        LogLevel::Warn
    } else {
        LogLevel::Error
    });
}

/// Greetings of every node.
pub const HELLO: Topic<Hello> = Topic::new("auc/hello", 16, 64, 16);
/// The simulator's state, every control step (the latest for late joiners). A subscriber holds
/// a few episodes' worth, so a process that falls behind for a while loses none.
pub const SIM_STATE: Topic<SimState> = Topic::new("auc/sim-state", 1, 4096, 1);
/// The controller's commands.
pub const COMMAND: Topic<Command> = Topic::new("auc/command", 0, 8, 1);
/// The learner's references (the latest for late joiners).
pub const REFERENCE: Topic<Reference> = Topic::new("auc/reference", 1, 8, 1);
/// Feedback from users and clients.
pub const FEEDBACK: Topic<Feedback> = Topic::new("auc/feedback", 0, 1024, 8);
/// Run-level instructions (the latest for late joiners).
pub const CONTROL: Topic<Control> = Topic::new("auc/control", 1, 16, 4);
/// The learner's answers to feedback.
pub const ACK: Topic<Ack> = Topic::new("auc/ack", 0, 1024, 1);
/// The learner's tallies of finished episodes (the latest for late joiners).
pub const TALLY: Topic<Tally> = Topic::new("auc/tally", 1, 64, 1);
/// Clients' requests to the coordinator.
pub const REQUEST: Topic<Request> = Topic::new("auc/request", 0, 64, 8);
/// The safety model's `p_safe` at the controller's anchor states (an episode's worth and more).
pub const SAFE: Topic<Safe> = Topic::new("auc/safe", 0, 4096, 1);
/// The moving geoms' poses with every state (the latest for late joiners); a viewer that falls
/// behind loses the oldest, which it would skip anyway.
pub const POSES: Topic<Poses> = Topic::new("auc/poses", 1, 64, 1);

/// The iceoryx2 configuration of a run: the defaults with `auc_<run>_` as the prefix of every
/// file it creates.
///
/// # Errors
/// A run name that cannot be part of a file name (letters, digits, `-` and `_` only).
pub fn run_config(run: &str) -> Result<Config, LinkError> {
    let bad = || LinkError {
        action: format!("naming the run {run:?}"),
        reason: "a run name is letters, digits, '-' and '_'".into(),
    };
    if run.is_empty()
        || !run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(bad());
    }
    let mut config = Config::default();
    config.global.prefix = FileName::new(format!("auc_{run}_").as_bytes()).map_err(|_| bad())?;
    Ok(config)
}

/// iceoryx2 0.10 creates each prefix's node-management segment (`<prefix>…​.global_mgmt` in
/// /dev/shm: node bookkeeping, no payload) readable and writable by every user, by design
/// (`GlobalManagementSegment::open_or_create` asks for global access); every other segment is
/// owner-only. A run's processes are one user's, so the run takes that segment back to 0600:
/// another user could otherwise corrupt the run's node bookkeeping.
fn restrict_global_management_segment(config: &Config) -> Result<(), LinkError> {
    use std::os::unix::fs::PermissionsExt as _;
    for entry in shm_files(config) {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.ends_with(".global_mgmt") {
            std::fs::set_permissions(entry.path(), std::fs::Permissions::from_mode(0o600))
                .map_err(|e| LinkError {
                    action: format!("making /dev/shm/{name} owner-only"),
                    reason: e.to_string(),
                })?;
        }
    }
    Ok(())
}

/// The run's files in /dev/shm (those under its prefix).
fn shm_files(config: &Config) -> Vec<std::fs::DirEntry> {
    let prefix = String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned();
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    entries
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .collect()
}

/// How long a shared-memory file of a run may stay empty before it counts as torn.
const TORN_AFTER: std::time::Duration = std::time::Duration::from_secs(2);

/// Removes the run's *torn* shared-memory files: empty ones, left by a process killed between
/// creating a segment and sizing it (iceoryx2 0.10 waits without end for such a file to be
/// sized when it cleans up after the dead process — in a new node's creation, in every node's
/// destruction and in [`remove_dead_nodes`]; seen as a coordinator that never ended after a
/// learner was killed mid-connection). A live process sizes its segment straight after making
/// it, so a file still empty after [`TORN_AFTER`] is torn; a younger empty one is waited on until
/// it is sized or old enough. Returns how many were removed.
fn remove_torn_segments(config: &Config) -> usize {
    let empty = || -> Vec<(std::path::PathBuf, std::time::SystemTime)> {
        shm_files(config)
            .into_iter()
            .filter_map(|e| {
                let meta = e.metadata().ok()?;
                let made = meta.modified().ok()?;
                (meta.is_file() && meta.len() == 0).then(|| (e.path(), made))
            })
            .collect()
    };
    let mut removed = 0;
    let started = std::time::Instant::now();
    loop {
        let mut young = false;
        for (path, made) in empty() {
            let age = made.elapsed().unwrap_or_default();
            if age >= TORN_AFTER {
                removed += usize::from(std::fs::remove_file(&path).is_ok());
            } else {
                young = true;
            }
        }
        // Bounded: a file made after the first look is left for the next cleanup.
        if !young || started.elapsed() > 2 * TORN_AFTER {
            return removed;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Removes what a run leaves behind once all its nodes are gone: the prefix's node-management
/// segment, which iceoryx2 keeps for the next node of the prefix (every other segment goes with
/// the last port or node that used it), and any other shared-memory file of the prefix — one a
/// process killed while iceoryx2 was making its services left, which no dead node's cleanup
/// claims (seen once in a fresh clone's suite: an `.event_mgmt` file after learners were killed
/// as they started). Returns whether there was anything.
///
/// # Safety
/// No node of the run may exist, in this process or another (iceoryx2's condition for removing
/// the segment): call it when the run has ended and its processes have exited.
///
/// # Errors
/// A bad run name, or a segment iceoryx2 cannot remove.
pub unsafe fn remove_run_leftovers<S: Service>(run: &str) -> Result<bool, LinkError> {
    let config = run_config(run)?;
    // SAFETY: the caller guarantees that no node of this run's prefix exists.
    let removed = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<S>(&config) }
        .map_err(|e| link_error(format!("removing the leftovers of run {run}"))(&e))?;
    // With no node of the run, every file under its prefix is one nobody will open again.
    let mut strays = false;
    for file in shm_files(&config) {
        strays |= std::fs::remove_file(file.path()).is_ok();
    }
    Ok(removed || strays)
}

/// What [`remove_unused_run_leftovers`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cleanup {
    /// The run's node-management segment is gone.
    Removed,
    /// There was nothing to remove.
    Nothing,
    /// This many nodes of the run are still alive (clients attached after its end): the
    /// segment is theirs, and the last to leave removes it.
    InUse(usize),
}

/// The nodes of run `run` that are not known dead (alive, or whose state this process cannot
/// read).
///
/// # Errors
/// A bad run name, or nodes iceoryx2 cannot list.
pub fn live_nodes<S: Service>(run: &str) -> Result<usize, LinkError> {
    let config = run_config(run)?;
    let mut live = 0;
    Node::<S>::list(&config, |state| {
        if !matches!(state, iceoryx2::node::NodeState::Dead(_)) {
            live += 1;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| link_error(format!("listing the nodes of run {run}"))(&e))?;
    Ok(live)
}

/// Removes what run `run` left behind, as [`remove_run_leftovers`], unless a node of it is
/// still alive: the run's coordinator calls it once its own nodes and children are gone, and a
/// client attached to the run when it ended calls it as it leaves.
///
/// # Safety
/// No node of the run may be created while it runs (iceoryx2's condition for removing the
/// segment, checked here for the nodes that exist already): call it once the run has left the
/// registry, whose entry a client needs to join.
///
/// # Errors
/// A bad run name, nodes iceoryx2 cannot list, or a segment it cannot remove.
pub unsafe fn remove_unused_run_leftovers<S: Service>(run: &str) -> Result<Cleanup, LinkError> {
    match live_nodes::<S>(run)? {
        0 => {
            // SAFETY: no node of the run exists, and the caller guarantees none is being made.
            let removed = unsafe { remove_run_leftovers::<S>(run) }?;
            Ok(if removed {
                Cleanup::Removed
            } else {
                Cleanup::Nothing
            })
        }
        n => Ok(Cleanup::InUse(n)),
    }
}

/// Removes the stale resources of every dead node of run `run` (a process killed without
/// cleaning up), so that a node restarted in its place finds a clean run. Returns how many were
/// removed, and why each of the others could not be: iceoryx2 cannot clean a node killed while
/// it was being made (before it had written its details, it falls back to the global
/// configuration's prefix); such a node holds no port, and a new node can start beside it.
///
/// # Errors
/// A bad run name, or nodes iceoryx2 cannot list.
pub fn remove_dead_nodes<S: Service>(run: &str) -> Result<(usize, Vec<String>), LinkError> {
    let config = run_config(run)?;
    remove_torn_segments(&config);
    let mut removed = 0;
    let mut failures = Vec::new();
    Node::<S>::list(&config, |state| {
        if let iceoryx2::node::NodeState::Dead(view) = state {
            match view.blocking_remove_stale_resources(std::time::Duration::from_secs(2)) {
                Ok(()) => removed += 1,
                Err(e) => failures.push(format!("{e:?}")),
            }
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| link_error(format!("listing the nodes of run {run}"))(&e))?;
    Ok((removed, failures))
}

/// A topic's data service and the event service beside it.
type TopicServices<S, T> = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>,
    iceoryx2::service::port_factory::event::PortFactory<S>,
);

/// A node of a run: where its topics are opened.
#[derive(Debug)]
pub struct Link<S: Service> {
    node: Node<S>,
    config: Config,
}

impl<S: Service> Drop for Link<S> {
    fn drop(&mut self) {
        // The node cleans up after the run's dead ones as it goes: not over a torn file.
        remove_torn_segments(&self.config);
    }
}

impl<S: Service> Link<S> {
    /// Joins run `run` as the node `name`.
    ///
    /// # Errors
    /// A bad run or node name, or a node iceoryx2 cannot create.
    pub fn join(run: &str, name: &str) -> Result<Self, LinkError> {
        let config = run_config(run)?;
        let node_name =
            NodeName::new(name).map_err(|e| link_error(format!("naming node {name}"))(&e))?;
        // A new node cleans up after the run's dead ones: not over a torn file.
        remove_torn_segments(&config);
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<S>()
            .map_err(|e| link_error(format!("creating node {name} of run {run}"))(&e))?;
        restrict_global_management_segment(&config)?;
        Ok(Self { node, config })
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<S> {
        &self.node
    }

    /// The run's configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    fn services<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<TopicServices<S, T>, LinkError> {
        let name = |suffix: &str| -> Result<ServiceName, LinkError> {
            let full = format!("{}{suffix}", topic.name);
            ServiceName::new(&full).map_err(|e| link_error(format!("naming topic {full}"))(&e))
        };
        let data = self
            .node
            .service_builder(&name("")?)
            .publish_subscribe::<T>()
            .history_size(topic.history)
            .subscriber_max_buffer_size(topic.buffer.max(topic.history))
            .max_publishers(topic.max_publishers)
            .max_subscribers(topic.max_subscribers)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| link_error(format!("opening topic {}", topic.name))(&e))?;
        let event = self
            .node
            .service_builder(&name("/event")?)
            .event()
            .open_or_create()
            .map_err(|e| link_error(format!("opening the event of topic {}", topic.name))(&e))?;
        Ok((data, event))
    }

    /// A sending end of `topic`.
    ///
    /// # Errors
    /// A topic iceoryx2 cannot open, or no room for another publisher.
    pub fn outbox<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Outbox<S, T>, LinkError> {
        let (data, event) = self.services(topic)?;
        Ok(Outbox {
            publisher: data
                .publisher_builder()
                .create()
                .map_err(|e| link_error(format!("publishing on {}", topic.name))(&e))?,
            notifier: event
                .notifier_builder()
                .create()
                .map_err(|e| link_error(format!("notifying on {}", topic.name))(&e))?,
            topic: topic.name,
        })
    }

    /// A receiving end of `topic`.
    ///
    /// # Errors
    /// A topic iceoryx2 cannot open, or no room for another subscriber.
    pub fn inbox<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Inbox<S, T>, LinkError> {
        let (data, _) = self.services(topic)?;
        Ok(Inbox {
            subscriber: data
                .subscriber_builder()
                .create()
                .map_err(|e| link_error(format!("subscribing to {}", topic.name))(&e))?,
            topic: topic.name,
        })
    }

    /// A wake-up for `topic`: woken whenever something is sent on it (attach it to a WaitSet,
    /// or wait on it). Kept apart from the [`Inbox`] so a node's driver can sleep on its
    /// node's topics while the node itself is borrowed to work.
    ///
    /// # Errors
    /// An event service iceoryx2 cannot open, or no room for another listener.
    pub fn wakeup<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Wakeup<S>, LinkError> {
        let (_, event) = self.services(topic)?;
        Ok(Wakeup {
            listener: event
                .listener_builder()
                .create()
                .map_err(|e| link_error(format!("listening on {}", topic.name))(&e))?,
            topic: topic.name,
        })
    }
}

/// The sending end of a topic.
#[derive(Debug)]
pub struct Outbox<S: Service, T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<S, T, ()>,
    notifier: Notifier<S>,
    topic: &'static str,
}

impl<S: Service, T: Debug + ZeroCopySend + Copy + 'static> Outbox<S, T> {
    /// Sends `value` and wakes the receivers. Returns how many subscribers it reached.
    ///
    /// # Errors
    /// A failed send or notification.
    pub fn send(&self, value: T) -> Result<usize, LinkError> {
        let reached = self
            .publisher
            .send_copy(value)
            .map_err(|e| link_error(format!("sending on {}", self.topic))(&e))?;
        self.notifier
            .notify()
            .map_err(|e| link_error(format!("waking the receivers of {}", self.topic))(&e))?;
        Ok(reached)
    }

    /// Connects subscribers that joined since the last send, delivering them the history (an
    /// idle publisher calls this now and then so late joiners get the latest sample).
    ///
    /// # Errors
    /// A connection failure.
    pub fn update_connections(&self) -> Result<(), LinkError> {
        self.publisher
            .update_connections()
            .map_err(|e| link_error(format!("connecting new subscribers of {}", self.topic))(&e))?;
        self.notifier
            .notify()
            .map_err(|e| link_error(format!("waking the receivers of {}", self.topic))(&e))?;
        Ok(())
    }
}

/// The receiving end of a topic.
#[derive(Debug)]
pub struct Inbox<S: Service, T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<S, T, ()>,
    topic: &'static str,
}

impl<S: Service, T: Debug + ZeroCopySend + Copy + 'static> Inbox<S, T> {
    /// The next sample, if one has arrived (a copy: the payloads are small and `Copy`).
    ///
    /// # Errors
    /// A receive failure.
    pub fn receive(&self) -> Result<Option<T>, LinkError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(|e| link_error(format!("receiving on {}", self.topic))(&e))?
            .map(|sample| *sample.payload()))
    }
}

/// Woken when something is sent on a topic.
#[derive(Debug)]
pub struct Wakeup<S: Service> {
    listener: Listener<S>,
    topic: &'static str,
}

impl<S: Service> Wakeup<S> {
    /// The listener, to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<S> {
        &self.listener
    }

    /// Takes the pending wake-ups off (without waiting); returns how many there were.
    ///
    /// # Errors
    /// A listener failure.
    pub fn clear(&self) -> Result<u64, LinkError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| link_error(format!("reading the wake-ups of {}", self.topic))(&e))
    }

    /// Waits up to `timeout` for a wake-up; returns how many it took off.
    ///
    /// # Errors
    /// A listener failure.
    pub fn wait(&self, timeout: std::time::Duration) -> Result<u64, LinkError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map_err(|e| link_error(format!("waiting on {}", self.topic))(&e))
    }
}

//! Wake-ups without busy polling: one iceoryx2 Event service per direction, and a WaitSet that
//! blocks on a listener with a timeout.
//!
//! A publisher notifies *after* its sample is queued, and a receiver drains the listener
//! *before* it looks for samples, so a wake-up can never be lost between "nothing there" and
//! "go to sleep": the pending notification makes the next wait return at once.

use super::Ipc;
use super::error::TransportError;
use super::node::{TransportNode, service_name};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{
    CallbackProgression, EventId, SignalHandlingMode, WaitSet, WaitSetBuilder,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use std::time::{Duration, Instant};

/// Event ids on `pegmarl/<run-id>/trajectories/event`.
pub mod learner_events {
    /// An actor published a chunk.
    pub const CHUNK_PUBLISHED: usize = 1;
    /// An actor created its policy subscriber: the learner must deliver the latest weights
    /// (iceoryx2 hands a late subscriber its history only when the publisher updates its
    /// connections).
    pub const POLICY_SUBSCRIBER_JOINED: usize = 2;
    /// Actor `i` stops on purpose (a signal, or the end of the run): event id
    /// `ACTOR_LEFT_BASE + i`. The learner stops asking chunks of it at once instead of after
    /// `transport.actor_timeout_ms`.
    pub const ACTOR_LEFT_BASE: usize = 8;
}

/// Event ids on `pegmarl/<run-id>/policy/event`.
pub mod actor_events {
    /// The learner published new weights.
    pub const POLICY_PUBLISHED: usize = 1;
}

/// Largest event id either service uses (an actor's leave notice for the highest id); keeps
/// the listeners' bit sets small.
const EVENT_ID_MAX: usize = learner_events::ACTOR_LEFT_BASE + crate::demand::MAX_DEMAND_IDS;

/// Which of the two event services.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Direction {
    /// Actors notify, the learner listens.
    ToLearner,
    /// The learner notifies, actors listen.
    ToActors,
}

/// Opens (or creates) the event service of one direction, sized from the node's actor slots.
pub(crate) fn event_service(
    node: &TransportNode,
    direction: Direction,
) -> Result<(EventFactory<Ipc>, String), TransportError> {
    let names = node.names();
    let name = match direction {
        Direction::ToLearner => names.trajectories_event.clone(),
        Direction::ToActors => names.policy_event.clone(),
    };
    let actors = node.max_actors();
    // Each side may run a replacement next to a dying predecessor until cleanup.
    let (notifiers, listeners) = match direction {
        Direction::ToLearner => (actors, 2),
        Direction::ToActors => (2, actors),
    };
    let factory = node
        .node()
        .service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(notifiers)
        .max_listeners(listeners)
        .max_nodes(actors + 2)
        .event_id_max_value(EVENT_ID_MAX)
        .open_or_create()
        .map_err(|e| TransportError::Service {
            service: name.clone(),
            reason: e.to_string(),
        })?;
    Ok((factory, name))
}

/// Creates a notifier on an event service.
pub(crate) fn notifier(
    factory: &EventFactory<Ipc>,
    service: &str,
) -> Result<Notifier<Ipc>, TransportError> {
    factory
        .notifier_builder()
        .create()
        .map_err(|e| TransportError::Port {
            port: "notifier",
            service: service.to_owned(),
            reason: e.to_string(),
        })
}

/// Sends one event id; a notification that reaches no listener is not an error (nobody is
/// waiting, and the sample itself is queued or counted elsewhere).
pub(crate) fn notify(
    notifier: &Notifier<Ipc>,
    event: usize,
    service: &str,
) -> Result<(), TransportError> {
    notifier
        .notify_with_custom_event_id(EventId::new(event))
        .map(|_| ())
        .map_err(|e| TransportError::Notify {
            service: service.to_owned(),
            reason: e.to_string(),
        })
}

/// A listener and the WaitSet that blocks on it.
#[derive(Debug)]
pub(crate) struct Waker {
    listener: Listener<Ipc>,
    waitset: WaitSet<Ipc>,
    service: String,
}

impl Waker {
    /// Creates a listener on the service and a WaitSet for it.
    pub(crate) fn create(
        factory: &EventFactory<Ipc>,
        service: &str,
    ) -> Result<Waker, TransportError> {
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| TransportError::Port {
                port: "listener",
                service: service.to_owned(),
                reason: e.to_string(),
            })?;
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| TransportError::Wait {
                service: service.to_owned(),
                reason: e.to_string(),
            })?;
        Ok(Waker {
            listener,
            waitset,
            service: service.to_owned(),
        })
    }

    /// Takes every pending notification without blocking; calls `on_event` with each id.
    pub(crate) fn drain(&self, mut on_event: impl FnMut(usize)) -> Result<(), TransportError> {
        self.listener
            .try_wait(|activation| on_event(activation.id.as_value()))
            .map(|_| ())
            .map_err(|e| TransportError::Wait {
                service: self.service.clone(),
                reason: e.to_string(),
            })
    }

    /// Blocks until a notification is pending or `timeout` passed. Does not consume the
    /// notification; [`Self::drain`] does.
    pub(crate) fn wait(&self, timeout: Duration) -> Result<(), TransportError> {
        let wait_error = |reason: String| TransportError::Wait {
            service: self.service.clone(),
            reason,
        };
        // Attached per wait so the WaitSet and the listener can live in one struct; attaching
        // is one epoll_ctl call.
        let guard = self
            .waitset
            .attach_notification(&self.listener)
            .map_err(|e| wait_error(e.to_string()))?;
        let result = self
            .waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, timeout);
        drop(guard);
        // An interrupted wait (EINTR) returns early; callers loop on their deadline.
        result.map(|_| ()).map_err(|e| wait_error(e.to_string()))
    }
}

/// When a wait with `timeout` from now ends; `None` if it never does.
pub(crate) fn deadline_after(timeout: Duration) -> Option<Instant> {
    Instant::now().checked_add(timeout)
}

/// Time left until `deadline` (`Duration::MAX` for none, zero once passed).
pub(crate) fn remaining(deadline: Option<Instant>) -> Duration {
    deadline.map_or(Duration::MAX, |d| {
        d.saturating_duration_since(Instant::now())
    })
}

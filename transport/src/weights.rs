//! `pegmarl/<run-id>/policy`: the learner publishes flat `f32` weights with a version header;
//! actors keep the newest.
//!
//! Unlike the trajectory stream this one is latest-wins on purpose: an actor only ever needs
//! the newest weights, and the learner must never block on a slow actor. Safe overflow is on,
//! every subscriber buffers one sample, and the service keeps a history of one so a late or
//! restarted actor gets the current weights. iceoryx2 delivers history only when the
//! publisher updates its connections, so a new [`PolicySubscriber`] announces itself on the
//! learner's event service and [`super::LearnerEndpoint`] answers with
//! [`PolicyPublisher::update_connections`].

use super::Ipc;
use super::demand::{DEMAND_BYTES, Demand};
use super::error::TransportError;
use super::node::{TransportNode, service_name};
use super::wake::{
    Direction, Waker, actor_events, deadline_after, event_service, learner_events, notifier,
    notify, remaining,
};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{AllocationStrategy, ZeroCopySend};
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::time::Duration;

/// First field of every [`PolicyHeader`]: the bytes `PMPW` as a little-endian `u32`.
pub const POLICY_MAGIC: u32 = u32::from_le_bytes(*b"PMPW");

/// First field of the header of a run's final weights (`PMFW`): the learner finished its budget
/// and publishes nothing after them, so an actor that receives them exits (0) instead of
/// collecting a share nobody trains on. Same layout as [`POLICY_MAGIC`]'s header.
pub const POLICY_FINAL_MAGIC: u32 = u32::from_le_bytes(*b"PMFW");

/// Version of the policy header layout (2: the [`Demand`] after the first 32 bytes).
pub const POLICY_LAYOUT_VERSION: u32 = 2;

/// The header next to every published weight vector. 552 bytes, no padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("pegmarl.PolicyHeader.v2")]
#[repr(C)]
pub struct PolicyHeader {
    /// [`POLICY_MAGIC`], or [`POLICY_FINAL_MAGIC`] for a finished run's last weights.
    pub magic: u32,
    /// Always [`POLICY_LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`super::run_id_hash`] of the learner's run id.
    pub run_id_hash: u64,
    /// Version of these weights; chunks collected with them carry it.
    pub policy_version: u64,
    /// Number of `f32` weights in the payload.
    pub num_params: u64,
    /// The chunks each actor is to collect with these weights.
    pub demand: Demand,
}

/// Size of a [`PolicyHeader`] on the wire.
pub const POLICY_HEADER_BYTES: usize = 32 + DEMAND_BYTES;

impl PolicyHeader {
    /// The header of weights `policy_version` of a run, `num_params` values long, asking
    /// nothing of anyone ([`Demand::default`]: every actor joins with one chunk).
    pub fn new(run_id_hash: u64, policy_version: u64, num_params: usize) -> PolicyHeader {
        PolicyHeader {
            magic: POLICY_MAGIC,
            layout_version: POLICY_LAYOUT_VERSION,
            run_id_hash,
            policy_version,
            num_params: num_params as u64,
            demand: Demand::default(),
        }
    }

    /// The header of a finished run's last weights ([`POLICY_FINAL_MAGIC`]).
    pub fn new_final(run_id_hash: u64, policy_version: u64, num_params: usize) -> PolicyHeader {
        PolicyHeader {
            magic: POLICY_FINAL_MAGIC,
            ..PolicyHeader::new(run_id_hash, policy_version, num_params)
        }
    }

    /// The header of weights `policy_version` with `demand`, final ones when `last`.
    pub fn for_version(
        run_id_hash: u64,
        policy_version: u64,
        num_params: usize,
        last: bool,
        demand: &Demand,
    ) -> Self {
        let header = if last {
            PolicyHeader::new_final(run_id_hash, policy_version, num_params)
        } else {
            PolicyHeader::new(run_id_hash, policy_version, num_params)
        };
        PolicyHeader {
            demand: *demand,
            ..header
        }
    }

    /// Whether these are a finished run's last weights.
    pub fn is_final(&self) -> bool {
        self.magic == POLICY_FINAL_MAGIC
    }

    /// The header's bytes, little-endian, in field order (as in shared memory).
    pub fn to_le_bytes(&self) -> [u8; POLICY_HEADER_BYTES] {
        let mut out = [0u8; POLICY_HEADER_BYTES];
        out[0..4].copy_from_slice(&self.magic.to_le_bytes());
        out[4..8].copy_from_slice(&self.layout_version.to_le_bytes());
        out[8..16].copy_from_slice(&self.run_id_hash.to_le_bytes());
        out[16..24].copy_from_slice(&self.policy_version.to_le_bytes());
        out[24..32].copy_from_slice(&self.num_params.to_le_bytes());
        out[32..].copy_from_slice(&self.demand.to_le_bytes());
        out
    }

    /// Reads a header from [`Self::to_le_bytes`]'s bytes; `None` unless exactly
    /// [`POLICY_HEADER_BYTES`] long. Values are checked by [`check_policy`].
    pub fn from_le_bytes(bytes: &[u8]) -> Option<PolicyHeader> {
        let bytes: &[u8; POLICY_HEADER_BYTES] = bytes.try_into().ok()?;
        let le32 = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
        let le64 = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().expect("8 bytes"));
        Some(PolicyHeader {
            magic: le32(0),
            layout_version: le32(4),
            run_id_hash: le64(8),
            policy_version: le64(16),
            num_params: le64(24),
            demand: Demand::from_le_bytes(bytes[32..].try_into().expect("demand bytes")),
        })
    }
}

/// Checks received weights against the actor's run and network size: the validation every
/// actor applies, whether the weights came through shared memory or over gRPC.
pub fn check_policy(
    header: &PolicyHeader,
    payload: &[f32],
    run_id_hash: u64,
    num_params: usize,
) -> Result<(), PolicyRejected> {
    if header.magic != POLICY_MAGIC && header.magic != POLICY_FINAL_MAGIC {
        return Err(PolicyRejected::WrongMagic { got: header.magic });
    }
    if header.layout_version != POLICY_LAYOUT_VERSION {
        return Err(PolicyRejected::WrongLayoutVersion {
            expected: POLICY_LAYOUT_VERSION,
            got: header.layout_version,
        });
    }
    if header.run_id_hash != run_id_hash {
        return Err(PolicyRejected::WrongRun {
            expected: run_id_hash,
            got: header.run_id_hash,
        });
    }
    if header.num_params != num_params as u64 || payload.len() != num_params {
        return Err(PolicyRejected::ParamCount {
            expected: num_params,
            header: header.num_params,
            payload: payload.len(),
        });
    }
    if let Some(index) = payload.iter().position(|w| !w.is_finite()) {
        return Err(PolicyRejected::NonFinite {
            index,
            value: payload[index],
        });
    }
    Ok(())
}

/// Why an actor ignored a published weight vector.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyRejected {
    /// The header does not start with [`POLICY_MAGIC`].
    #[error("wrong policy magic: got = {got:#010x}")]
    WrongMagic {
        /// The header's value.
        got: u32,
    },
    /// The header layout version differs from [`POLICY_LAYOUT_VERSION`].
    #[error("wrong policy layout version: expected = {expected}, got = {got}")]
    WrongLayoutVersion {
        /// [`POLICY_LAYOUT_VERSION`].
        expected: u32,
        /// The header's value.
        got: u32,
    },
    /// Weights of another run.
    #[error("policy from another run: expected_run_hash = {expected:#018x}, got = {got:#018x}")]
    WrongRun {
        /// The actor's run hash.
        expected: u64,
        /// The header's value.
        got: u64,
    },
    /// The parameter count differs from the actor's networks.
    #[error(
        "policy parameter count mismatch: expected = {expected}, header = {header}, payload = {payload}"
    )]
    ParamCount {
        /// The actor's parameter count.
        expected: usize,
        /// [`PolicyHeader::num_params`].
        header: u64,
        /// Length of the received slice.
        payload: usize,
    },
    /// A NaN or infinity among the weights.
    #[error("non-finite policy weight: index = {index}, value = {value}")]
    NonFinite {
        /// Index of the first bad weight.
        index: usize,
        /// Its value.
        value: f32,
    },
}

/// An actor's policy counters.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PolicyCounters {
    /// Weight vectors taken from shared memory.
    pub received: u64,
    /// Of those, accepted.
    pub accepted: u64,
    /// Of those, rejected (see [`PolicySubscriber::last_rejection`]).
    pub rejected: u64,
    /// Why the last rejected vector was rejected.
    pub last_rejection: Option<String>,
}

impl PolicyCounters {
    /// These counts followed by `later`'s (a subscriber replaced by a new one): sums, and the
    /// later last rejection if it has one.
    pub fn then(&self, later: &PolicyCounters) -> PolicyCounters {
        PolicyCounters {
            received: self.received + later.received,
            accepted: self.accepted + later.accepted,
            rejected: self.rejected + later.rejected,
            last_rejection: later
                .last_rejection
                .clone()
                .or_else(|| self.last_rejection.clone()),
        }
    }
}

type PolicyService = PortFactory<Ipc, [f32], PolicyHeader>;

fn policy_service(node: &TransportNode) -> Result<(PolicyService, String), TransportError> {
    let name = node.names().policy.clone();
    let factory = node
        .node()
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<PolicyHeader>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        // The weights in use plus the next ones being taken.
        .subscriber_max_borrowed_samples(2)
        // A learner and its restarted successor until the dead one is cleaned up.
        .max_publishers(2)
        .max_subscribers(node.max_actors())
        .max_nodes(node.max_actors() + 2)
        .open_or_create()
        .map_err(|e| TransportError::Service {
            service: name.clone(),
            reason: e.to_string(),
        })?;
    Ok((factory, name))
}

/// The learner's end of the policy stream.
#[derive(Debug)]
pub struct PolicyPublisher {
    publisher: Publisher<Ipc, [f32], PolicyHeader>,
    notifier: Notifier<Ipc>,
    _service: PolicyService,
    _event_service: EventFactory<Ipc>,
    service: String,
    event_service: String,
    run_id_hash: u64,
    num_params: usize,
    published: u64,
    /// The last weights published (version, values), for [`Self::revise`].
    last_sent: Option<(u64, Vec<f32>)>,
}

impl PolicyPublisher {
    /// Creates the publisher for weight vectors of exactly `num_params` values.
    pub fn create(
        node: &TransportNode,
        num_params: usize,
    ) -> Result<PolicyPublisher, TransportError> {
        if num_params == 0 {
            return Err(TransportError::WeightsLength {
                expected: 1,
                got: 0,
            });
        }
        let (factory, service) = policy_service(node)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(num_params)
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .map_err(|e| TransportError::Port {
                port: "publisher",
                service: service.clone(),
                reason: e.to_string(),
            })?;
        let (event_factory, event_service) = event_service(node, Direction::ToActors)?;
        let notifier = notifier(&event_factory, &event_service)?;
        Ok(PolicyPublisher {
            publisher,
            notifier,
            _service: factory,
            _event_service: event_factory,
            service,
            event_service,
            run_id_hash: node.run_id_hash(),
            num_params,
            published: 0,
            last_sent: None,
        })
    }

    /// The parameter count of every weight vector.
    pub fn num_params(&self) -> usize {
        self.num_params
    }

    /// [`super::run_id_hash`] of the run the weights are published for.
    pub fn run_id_hash(&self) -> u64 {
        self.run_id_hash
    }

    /// Weight vectors published so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Publishes `weights` as `version` with the chunks each actor is to collect with them,
    /// and wakes the actors; returns how many subscribers got it. Zero is not an error: the
    /// history keeps the weights for actors that join later.
    pub fn publish(
        &mut self,
        version: u64,
        weights: &[f32],
        demand: &Demand,
    ) -> Result<usize, TransportError> {
        let receivers = self.send(version, weights, false, demand)?;
        match &mut self.last_sent {
            Some((v, w)) => {
                *v = version;
                w.clear();
                w.extend_from_slice(weights);
            }
            None => self.last_sent = Some((version, weights.to_vec())),
        }
        Ok(receivers)
    }

    /// Publishes the last weights again with a new split of their chunks (actors came or went
    /// within the iteration); `None` before any weights were published.
    pub fn revise(&mut self, demand: &Demand) -> Result<Option<usize>, TransportError> {
        let Some((version, weights)) = self.last_sent.take() else {
            return Ok(None);
        };
        let sent = self.send(version, &weights, false, demand);
        self.last_sent = Some((version, weights));
        sent.map(Some)
    }

    /// Publishes a finished run's last weights ([`POLICY_FINAL_MAGIC`]): actors exit on them,
    /// and so does an actor that joins later (they stay the history).
    pub fn publish_final(
        &mut self,
        version: u64,
        weights: &[f32],
    ) -> Result<usize, TransportError> {
        self.send(version, weights, true, &Demand::default())
    }

    fn send(
        &mut self,
        version: u64,
        weights: &[f32],
        last: bool,
        demand: &Demand,
    ) -> Result<usize, TransportError> {
        if weights.len() != self.num_params {
            return Err(TransportError::WeightsLength {
                expected: self.num_params,
                got: weights.len(),
            });
        }
        if let Some(index) = weights.iter().position(|w| !w.is_finite()) {
            return Err(TransportError::NonFiniteWeights {
                index,
                value: weights[index],
            });
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(weights.len())
            .map_err(|e| TransportError::Loan {
                service: self.service.clone(),
                reason: e.to_string(),
            })?
            .write_from_slice(weights);
        *sample.user_header_mut() =
            PolicyHeader::for_version(self.run_id_hash, version, weights.len(), last, demand);
        let receivers = sample.send().map_err(|e| TransportError::Send {
            service: self.service.clone(),
            reason: e.to_string(),
        })?;
        self.published += 1;
        // The weights are published; a lost wake-up only delays actors until their next wake.
        if let Err(e) = notify(
            &self.notifier,
            actor_events::POLICY_PUBLISHED,
            &self.event_service,
        ) {
            tracing::warn!(policy_version = version, "policy wake-up lost: {e}");
        }
        Ok(receivers)
    }

    /// Connects subscribers that joined since the last publish and hands them the latest
    /// weights (the history), then wakes them.
    pub fn update_connections(&self) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| TransportError::Send {
                service: self.service.clone(),
                reason: e.to_string(),
            })?;
        notify(
            &self.notifier,
            actor_events::POLICY_PUBLISHED,
            &self.event_service,
        )
    }
}

/// Which weights an actor collected with: the version and the learner process (publisher
/// port) that published it. A restarted learner publishes from a new port, so weights of a
/// version an actor has already used count as new when they come from another learner (the
/// resumed learner waits for a share of exactly that version again).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyStamp {
    /// The policy version.
    pub version: u64,
    /// Who published them: the iceoryx2 publisher's id on shared memory, the stream's
    /// connection number on the gRPC route ([`PolicyStamp::new`]).
    source: u128,
    /// A finished run's last weights ([`PolicyHeader::is_final`]).
    last: bool,
    /// [`Demand::revision`]: the same weights published again with a new split of their
    /// chunks.
    pub revision: u32,
}

impl PolicyStamp {
    /// Weights of `version` from `source`, an identity of the publishing learner that changes
    /// when the learner is restarted (each route has its own; stamps of different routes are
    /// never compared).
    pub fn new(version: u64, source: u128) -> Self {
        Self {
            version,
            source,
            last: false,
            revision: 0,
        }
    }

    /// The stamp of weights with `header` from `source`.
    pub fn of(header: &PolicyHeader, source: u128) -> Self {
        Self {
            last: header.is_final(),
            revision: header.demand.revision,
            ..Self::new(header.policy_version, source)
        }
    }

    /// Whether these are a finished run's last weights: no newer ones will come.
    pub fn is_final(&self) -> bool {
        self.last
    }

    /// Whether weights stamped `self` are newer for an actor than the ones it last used
    /// (`last`): a higher version (or the same one with a later revision of its demand) from
    /// the same learner, or any version from another learner.
    pub fn is_newer_than(&self, last: Option<&PolicyStamp>) -> bool {
        last.is_none_or(|l| {
            self.source != l.source
                || self.version > l.version
                || (self.version == l.version && self.revision > l.revision)
        })
    }

    /// Whether `self` and `other` are the same weights (version and learner), whatever the
    /// revision of their demand.
    pub fn same_weights(&self, other: &PolicyStamp) -> bool {
        self.source == other.source && self.version == other.version
    }
}

/// A validated weight vector, borrowed from the subscriber.
#[derive(Debug, Clone, Copy)]
pub struct PolicyView<'a> {
    header: &'a PolicyHeader,
    weights: &'a [f32],
    publisher: UniquePublisherId,
}

impl<'a> PolicyView<'a> {
    /// Version and publishing learner of these weights.
    pub fn stamp(&self) -> PolicyStamp {
        PolicyStamp::of(self.header, self.publisher.value())
    }

    /// The policy version.
    pub fn version(&self) -> u64 {
        self.header.policy_version
    }

    /// The flat weights.
    pub fn weights(&self) -> &'a [f32] {
        self.weights
    }

    /// The header.
    pub fn header(&self) -> &'a PolicyHeader {
        self.header
    }
}

/// An actor's end of the policy stream: keeps the newest valid weights.
#[derive(Debug)]
pub struct PolicySubscriber {
    subscriber: Subscriber<Ipc, [f32], PolicyHeader>,
    waker: Waker,
    latest: Option<Sample<Ipc, [f32], PolicyHeader>>,
    _service: PolicyService,
    _event_service: EventFactory<Ipc>,
    _learner_event_service: EventFactory<Ipc>,
    service: String,
    run_id_hash: u64,
    num_params: usize,
    counters: PolicyCounters,
    last_rejection: Option<PolicyRejected>,
}

impl PolicySubscriber {
    /// Subscribes to weight vectors of `num_params` values and tells the learner (if one is
    /// listening) to hand over the latest ones.
    pub fn create(
        node: &TransportNode,
        num_params: usize,
    ) -> Result<PolicySubscriber, TransportError> {
        let (factory, service) = policy_service(node)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|e| TransportError::Port {
                port: "subscriber",
                service: service.clone(),
                reason: e.to_string(),
            })?;
        let (event_factory, event_name) = event_service(node, Direction::ToActors)?;
        let waker = Waker::create(&event_factory, &event_name)?;
        let (learner_factory, learner_event_name) = event_service(node, Direction::ToLearner)?;
        {
            // Announced once; a learner that is not listening yet delivers on its first
            // publish anyway, since sending updates connections.
            let join = notifier(&learner_factory, &learner_event_name)?;
            notify(
                &join,
                learner_events::POLICY_SUBSCRIBER_JOINED,
                &learner_event_name,
            )?;
        }
        Ok(PolicySubscriber {
            subscriber,
            waker,
            latest: None,
            _service: factory,
            _event_service: event_factory,
            _learner_event_service: learner_factory,
            service,
            run_id_hash: node.run_id_hash(),
            num_params,
            counters: PolicyCounters::default(),
            last_rejection: None,
        })
    }

    /// Policy counters.
    pub fn counters(&self) -> &PolicyCounters {
        &self.counters
    }

    /// The most recent rejection, if any.
    pub fn last_rejection(&self) -> Option<&PolicyRejected> {
        self.last_rejection.as_ref()
    }

    /// Takes everything queued, keeping the newest valid weights (the newest by arrival: a
    /// learner restarted from an older checkpoint is followed, not ignored).
    fn take_queued(&mut self) -> Result<(), TransportError> {
        self.waker.drain(|_| {})?;
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(sample)) => sample,
                Ok(None) => return Ok(()),
                Err(e) => {
                    return Err(TransportError::Receive {
                        service: self.service.clone(),
                        reason: e.to_string(),
                    });
                }
            };
            self.counters.received += 1;
            match check_policy(
                sample.user_header(),
                sample.payload(),
                self.run_id_hash,
                self.num_params,
            ) {
                Ok(()) => {
                    self.counters.accepted += 1;
                    self.latest = Some(sample);
                }
                Err(reason) => {
                    self.counters.rejected += 1;
                    self.counters.last_rejection = Some(reason.to_string());
                    tracing::warn!(
                        policy_version = sample.user_header().policy_version,
                        "rejected policy weights: {reason}"
                    );
                    self.last_rejection = Some(reason);
                }
            }
        }
    }

    fn latest_view(&self) -> Option<PolicyView<'_>> {
        self.latest.as_ref().map(|s| PolicyView {
            header: s.user_header(),
            weights: s.payload(),
            publisher: s.origin(),
        })
    }

    /// The newest valid weights received so far, without blocking.
    pub fn latest(&mut self) -> Result<Option<PolicyView<'_>>, TransportError> {
        self.take_queued()?;
        Ok(self.latest_view())
    }

    /// Blocks (on a WaitSet) until weights of version `>= min_version` are here or `timeout`
    /// passed; `Ok(None)` on timeout.
    pub fn wait_for_version(
        &mut self,
        min_version: u64,
        timeout: Duration,
    ) -> Result<Option<PolicyView<'_>>, TransportError> {
        self.wait_until(|s| s.user_header().policy_version >= min_version, timeout)
    }

    /// Blocks (on a WaitSet) until weights newer than `last` are here
    /// ([`PolicyStamp::is_newer_than`]: a higher version, or weights of a restarted learner)
    /// or `timeout` passed; `Ok(None)` on timeout. `last = None` takes any weights.
    pub fn wait_for_newer(
        &mut self,
        last: Option<&PolicyStamp>,
        timeout: Duration,
    ) -> Result<Option<PolicyView<'_>>, TransportError> {
        self.wait_until(
            |s| PolicyStamp::of(s.user_header(), s.origin().value()).is_newer_than(last),
            timeout,
        )
    }

    /// Blocks (on a WaitSet) until the learner publishes or `timeout` passed, without taking
    /// the weights. An actor whose chunk found no learner waits here instead of retrying in a
    /// loop: a (re)started learner publishes its weights as soon as it subscribed.
    pub fn wait_for_learner(&mut self, timeout: Duration) -> Result<(), TransportError> {
        // Notifications that are already pending belong to weights already published; only a
        // new one may end the wait early.
        self.waker.drain(|_| {})?;
        self.waker.wait(timeout)
    }

    fn wait_until(
        &mut self,
        ready: impl Fn(&Sample<Ipc, [f32], PolicyHeader>) -> bool,
        timeout: Duration,
    ) -> Result<Option<PolicyView<'_>>, TransportError> {
        let deadline = deadline_after(timeout);
        loop {
            self.take_queued()?;
            if self.latest.as_ref().is_some_and(&ready) {
                return Ok(self.latest_view());
            }
            let left = remaining(deadline);
            if left.is_zero() {
                return Ok(None);
            }
            self.waker.wait(left)?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn header_bytes_are_pinned_and_round_trip() {
        assert_eq!(size_of::<PolicyHeader>(), POLICY_HEADER_BYTES);
        assert_eq!(offset_of!(PolicyHeader, policy_version), 16);
        let h = PolicyHeader::new(0x1122_3344_5566_7788, 5, 12);
        let bytes = h.to_le_bytes();
        assert_eq!(&bytes[0..4], b"PMPW");
        assert_eq!(&bytes[16..24], &5u64.to_le_bytes());
        assert_eq!(PolicyHeader::from_le_bytes(&bytes), Some(h));
        assert_eq!(PolicyHeader::from_le_bytes(&bytes[1..]), None);
    }

    #[test]
    fn a_finished_runs_last_weights_are_valid_weights_whose_stamp_says_so() {
        let last = PolicyHeader::new_final(7, 5, 3);
        assert_eq!(&last.to_le_bytes()[..4], b"PMFW");
        assert_eq!(PolicyHeader::from_le_bytes(&last.to_le_bytes()), Some(last));
        assert_eq!(check_policy(&last, &[0.0; 3], 7, 3), Ok(()));
        // Still checked like any weights.
        assert!(check_policy(&last, &[0.0; 3], 8, 3).is_err());
        let stamp = PolicyStamp::of(&last, 1);
        assert!(stamp.is_final());
        assert!(stamp.is_newer_than(Some(&PolicyStamp::new(4, 1))));
        assert!(!PolicyStamp::of(&PolicyHeader::new(7, 5, 3), 1).is_final());
        assert_eq!(
            PolicyHeader::for_version(7, 5, 3, true, &Demand::default()),
            last
        );
    }

    #[test]
    fn a_revised_demand_makes_the_same_weights_newer() {
        let demand = |revision| Demand {
            revision,
            ..Demand::split(0, 4, &[0, 1], &[])
        };
        let h =
            |version, revision| PolicyHeader::for_version(7, version, 3, false, &demand(revision));
        assert_eq!(offset_of!(PolicyHeader, demand), 32);
        assert_eq!(
            PolicyHeader::from_le_bytes(&h(5, 2).to_le_bytes()),
            Some(h(5, 2))
        );
        let used = PolicyStamp::of(&h(5, 0), 1);
        let revised = PolicyStamp::of(&h(5, 1), 1);
        assert!(revised.is_newer_than(Some(&used)));
        assert!(revised.same_weights(&used));
        assert!(!used.is_newer_than(Some(&revised)));
        // A newer version is newer whatever the revisions; another learner's always is.
        assert!(PolicyStamp::of(&h(6, 0), 1).is_newer_than(Some(&revised)));
        assert!(!PolicyStamp::of(&h(4, 9), 1).is_newer_than(Some(&revised)));
        assert!(PolicyStamp::of(&h(4, 0), 2).is_newer_than(Some(&revised)));
        assert!(!PolicyStamp::of(&h(5, 0), 2).same_weights(&used));
    }

    #[test]
    fn check_policy_names_what_is_wrong() {
        let h = PolicyHeader::new(7, 1, 3);
        assert_eq!(check_policy(&h, &[0.0; 3], 7, 3), Ok(()));
        assert_eq!(
            check_policy(&h, &[0.0; 3], 8, 3),
            Err(PolicyRejected::WrongRun {
                expected: 8,
                got: 7
            })
        );
        assert_eq!(
            check_policy(&h, &[0.0; 2], 7, 3),
            Err(PolicyRejected::ParamCount {
                expected: 3,
                header: 3,
                payload: 2
            })
        );
        assert!(matches!(
            check_policy(&h, &[0.0, f32::NAN, 0.0], 7, 3),
            Err(PolicyRejected::NonFinite { index: 1, value }) if value.is_nan()
        ));
        let mut bad = h;
        bad.layout_version = 1;
        assert!(matches!(
            check_policy(&bad, &[0.0; 3], 7, 3),
            Err(PolicyRejected::WrongLayoutVersion { got: 1, .. })
        ));
    }
}

//! The learner's side of the transport in one value: trajectories in, weights out, and the
//! glue between them (a newly joined actor gets the latest weights while the learner waits
//! for chunks).

use super::chunk::ChunkDims;
use super::demand::Demand;
use super::error::TransportError;
use super::node::TransportNode;
use super::remote::RemoteChunkSender;
use super::trajectory::{ReceivedChunk, TrajectoryReceiver};
use super::weights::PolicyPublisher;
use pegmarl_core::env::ValueBounds;
use std::ops::RangeInclusive;
use std::time::Duration;

/// [`TrajectoryReceiver`] plus [`PolicyPublisher`].
#[derive(Debug)]
pub struct LearnerEndpoint {
    trajectories: TrajectoryReceiver,
    policy: PolicyPublisher,
}

impl LearnerEndpoint {
    /// Subscribes to chunks of `dims` (largest chunk) collected with `policy_versions` whose
    /// values lie in `values` (the scenario's [`ValueBounds`]), and publishes weight vectors of
    /// `num_params` values.
    pub fn create(
        node: &TransportNode,
        dims: ChunkDims,
        policy_versions: RangeInclusive<u64>,
        num_params: usize,
        values: ValueBounds,
    ) -> Result<LearnerEndpoint, TransportError> {
        Ok(LearnerEndpoint {
            trajectories: TrajectoryReceiver::create(node, dims, policy_versions, values)?,
            policy: PolicyPublisher::create(node, num_params)?,
        })
    }

    /// Publishes weights `version` with `demand` (see [`PolicyPublisher::publish`]).
    pub fn publish_policy(
        &mut self,
        version: u64,
        weights: &[f32],
        demand: &Demand,
    ) -> Result<usize, TransportError> {
        self.policy.publish(version, weights, demand)
    }

    /// Publishes the last weights again with `demand` ([`PolicyPublisher::revise`]).
    pub fn revise_demand(&mut self, demand: &Demand) -> Result<Option<usize>, TransportError> {
        self.policy.revise(demand)
    }

    /// Publishes a finished run's last weights ([`PolicyPublisher::publish_final`]): every
    /// actor, and any that joins later, exits on them.
    pub fn publish_final_policy(
        &mut self,
        version: u64,
        weights: &[f32],
    ) -> Result<usize, TransportError> {
        self.policy.publish_final(version, weights)
    }

    /// Waits for the next accepted chunk like [`TrajectoryReceiver::recv_timeout`], and hands
    /// the latest weights to every actor that announces itself meanwhile.
    pub fn recv_timeout(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<ReceivedChunk>, TransportError> {
        let policy = &self.policy;
        self.trajectories
            .recv_timeout_with(timeout, &mut || policy.update_connections())
    }

    /// The trajectory receiver (counters, accepted policy versions).
    pub fn trajectories(&self) -> &TrajectoryReceiver {
        &self.trajectories
    }

    /// The trajectory receiver, mutably (e.g. [`TrajectoryReceiver::set_policy_versions`]).
    pub fn trajectories_mut(&mut self) -> &mut TrajectoryReceiver {
        &mut self.trajectories
    }

    /// Opens the receiver's inbox for chunks of remote actors
    /// ([`TrajectoryReceiver::open_remote_inbox`]).
    pub fn open_remote_inbox(
        &mut self,
        capacity: usize,
    ) -> Result<RemoteChunkSender, TransportError> {
        self.trajectories.open_remote_inbox(capacity)
    }

    /// The policy publisher.
    pub fn policy(&self) -> &PolicyPublisher {
        &self.policy
    }
}

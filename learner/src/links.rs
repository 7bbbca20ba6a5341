//! The learner's links to its actors: the iceoryx2 endpoint and, when served, the gRPC ingest
//! of actors on other hosts. Weights go out on both with the iteration's [`Demand`].

use crate::error::LearnerError;
use crate::ingest::{IngestOptions, IngestServer, IngestSummary};
use crate::trainer::Trainer;
use pegmarl_core::rollout::Rollout;
use pegmarl_transport::{
    ChunkLayout, Demand, LearnerEndpoint, ReceiverCounters, TransportError, TransportNode,
    rollout_chunk,
};
use tokio::net::TcpListener;

/// The learner's links to its actors: the iceoryx2 endpoint (chunks in, weights out) and, when
/// served, the gRPC ingest of actors on other hosts.
#[derive(Debug)]
pub struct Links {
    /// The iceoryx2 endpoint (chunks in, weights out).
    pub endpoint: LearnerEndpoint,
    remote: Option<IngestServer>,
    // Dropped last: the endpoint's ports belong to this node.
    _node: TransportNode,
}

impl Links {
    /// Opens the run's iceoryx2 services for chunks laid out like `template` and, with a
    /// listener, starts the gRPC ingest feeding the same receiver, requiring the run's token
    /// ([`crate::ingest_token`], under `run_dir`).
    pub fn open(
        trainer: &Trainer,
        template: &Rollout,
        grpc: Option<TcpListener>,
        run_dir: &std::path::Path,
        handle: &tokio::runtime::Handle,
    ) -> Result<Links, LearnerError> {
        let config = trainer.config();
        let token = match grpc {
            Some(_) => crate::ingest_token::ingest_token(&config.transport, run_dir)?,
            None => None,
        };
        let max_dims = rollout_chunk::dims_of(template);
        let node = TransportNode::create(&config.transport, config.actors.max_ids(), "learner")?;
        let version = trainer.iteration();
        let weights_len = trainer.policy_weights().len();
        // Chunks whose rewards, states or episode summaries no env of the scenario could have
        // produced are rejected (and counted) like malformed ones.
        let values = trainer.spec().value_bounds;
        let mut endpoint =
            LearnerEndpoint::create(&node, max_dims, version..=version, weights_len, values)?;
        let remote = match grpc {
            Some(listener) => Some(IngestServer::start(
                handle,
                listener,
                endpoint.open_remote_inbox(config.transport.learner_queue_chunks)?,
                node.run_id_hash(),
                ChunkLayout::new(max_dims)
                    .map_err(TransportError::from)?
                    .total_len(),
                weights_len,
                IngestOptions {
                    token,
                    ..IngestOptions::from_transport(&config.transport, config.actors.max_ids())
                },
            )?),
            None => None,
        };
        Ok(Links {
            endpoint,
            remote,
            _node: node,
        })
    }

    /// Where the gRPC ingest listens, when served.
    pub fn grpc_addr(&self) -> Option<std::net::SocketAddr> {
        self.remote.as_ref().map(IngestServer::local_addr)
    }

    /// Publishes weights with the chunks each actor is to collect with them, to the
    /// same-host actors (iceoryx2) and, if served, the remote ones.
    pub fn publish(
        &mut self,
        version: u64,
        weights: &[f32],
        demand: &Demand,
    ) -> Result<(), LearnerError> {
        self.endpoint.publish_policy(version, weights, demand)?;
        if let Some(server) = &self.remote {
            server.publish_policy(version, weights, demand);
        }
        Ok(())
    }

    /// Publishes the last weights again with a new split of their chunks, on both routes.
    pub fn revise(&mut self, demand: &Demand) -> Result<(), LearnerError> {
        self.endpoint.revise_demand(demand)?;
        if let Some(server) = &self.remote {
            server.revise_demand(demand);
        }
        Ok(())
    }

    /// Publishes the finished run's last weights to every actor of both routes: they exit.
    pub fn publish_final(&mut self, version: u64, weights: &[f32]) -> Result<(), LearnerError> {
        self.endpoint.publish_final_policy(version, weights)?;
        if let Some(server) = &self.remote {
            server.publish_final_policy(version, weights);
        }
        Ok(())
    }

    /// Stops the gRPC ingest; returns the receiver's final counters and, if it was served,
    /// the ingest's.
    pub fn shutdown(
        self,
        handle: &tokio::runtime::Handle,
    ) -> Result<(ReceiverCounters, Option<IngestSummary>), LearnerError> {
        let ingest = match self.remote {
            Some(server) => Some(server.shutdown_blocking(handle)?),
            None => None,
        };
        Ok((self.endpoint.trajectories().counters().clone(), ingest))
    }
}

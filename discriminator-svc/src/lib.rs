//! The PegMARL discriminator service (DESIGN §5).
//!
//! The service owns every agent's personalized demonstrations and, per agent, a behavior
//! discriminator `D_φ(s_i, a_i)` and a transition discriminator `D_φ̄(s_i, a_i, s_i')`. Clients
//! train them with `Update` and ask for shaped rewards with `ShapedReward`
//! (`pegmarl.discriminator.v1`, see `proto/`).
//!
//! Modules, one concept each:
//! - [`model`]: the discriminator pair, input encoding, scoring and the BCE training step;
//! - [`reward`]: shaped-reward math (pure functions of the logits);
//! - [`state`]: versioned immutable snapshots for readers, the writer's training state;
//! - [`validate`]: request validation naming field and row;
//! - [`service`]: the tonic service;
//! - [`settings`]: what the service is configured with (the service's part of a run config);
//! - [`persist`]: checkpoint files;
//! - [`inspect`]: a gridworld run's discriminators as maps over the grid, from its checkpoint;
//! - [`metrics`]: per-RPC counters and their periodic log line;
//! - [`error`]: the error type and its mapping to `tonic::Status`;
//! - `test_util` (feature `test-util`): the service in a test's own process on a loopback port.
//!
//! [`serve`] runs the gRPC server (with health and reflection) on a bound listener until the
//! shutdown future resolves, then writes a checkpoint if a checkpoint directory is configured.
//! The optional bearer-token check is [`pegmarl_proto::auth::BearerAuth`], shared with the
//! learner's ingest.
#![deny(missing_docs)]

pub mod cli;
pub mod demos_root;
pub mod error;
pub mod inspect;
pub mod metrics;
pub mod model;
pub mod persist;
pub mod reward;
pub mod service;
pub mod settings;
pub mod state;
#[cfg(feature = "test-util")]
pub mod test_util;
mod update;
pub mod validate;

pub use error::ServiceError;
pub use service::Discriminator;
pub use settings::ServiceSettings;

use pegmarl_core::config::ServiceConfig;
use pegmarl_core::demo::DemoSet;
use pegmarl_proto::discriminator::v1::discriminator_service_server::DiscriminatorServiceServer;
use std::time::Duration;
use tokio::net::TcpListener;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::server::TcpIncoming;

/// Serves `discriminator` on `listener` until `shutdown` resolves: the discriminator RPCs
/// (behind the bearer token if one is configured), `grpc.health.v1` and server reflection v1 and
/// v1alpha, over TLS when `[service.tls]` has a certificate and key. On shutdown it stops
/// accepting, lets in-flight requests finish, marks itself not serving and writes a checkpoint
/// when `service.checkpoint_dir` is set.
pub async fn serve(
    discriminator: Discriminator,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServiceError> {
    // TLS files are read before anything else starts, so a bad one fails the start.
    let server = tls_server(&discriminator.settings().service)?;
    serve_with(server, discriminator, listener, shutdown).await
}

/// [`serve`] with a server builder made beforehand by [`tls_server`] (the command line reads
/// the TLS files before it announces its address, and only once).
pub async fn serve_with(
    mut server: tonic::transport::Server,
    discriminator: Discriminator,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServiceError> {
    let addr = listener
        .local_addr()
        .map_err(|e| ServiceError::Transport(format!("listener address: {e}")))?;
    let settings = discriminator.settings().clone();
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<DiscriminatorServiceServer<Discriminator>>()
        .await;
    let (reflection_v1, reflection_v1alpha) = pegmarl_proto::reflection::servers(
        <DiscriminatorServiceServer<Discriminator> as tonic::server::NamedService>::NAME,
    )
    .map_err(|e| ServiceError::Internal(format!("reflection: {e}")))?;
    let api = InterceptedService::new(
        discriminator.clone().into_server(),
        pegmarl_proto::auth::BearerAuth::new(settings.service.token.as_deref()),
    );
    let reporter = {
        let d = discriminator.clone();
        let every = Duration::from_secs(settings.service.metrics_interval_s);
        tokio::spawn(async move {
            d.metrics()
                .report_every(every, std::future::pending())
                .await
        })
    };
    tracing::info!(
        %addr,
        scenario = %settings.scenario,
        mode = %settings.mode,
        agents = discriminator.layouts().len(),
        model_version = discriminator.model_version(),
        auth = settings.service.token.is_some(),
        tls = settings.service.tls.server_files().is_some(),
        "discriminator service listening"
    );
    let incoming = TcpIncoming::from(listener).with_nodelay(Some(true));
    let result = server
        .add_service(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(api)
        .serve_with_incoming_shutdown(incoming, shutdown)
        .await
        .map_err(|e| ServiceError::Transport(e.to_string()));
    reporter.abort();
    health_reporter
        .set_not_serving::<DiscriminatorServiceServer<Discriminator>>()
        .await;
    discriminator.metrics().log_interval();
    if settings.service.checkpoint_dir.is_some() {
        discriminator.checkpoint().await?;
    }
    tracing::info!(%addr, "discriminator service stopped");
    result
}

/// A server builder with the TLS of `[service.tls]` when it has a certificate and key; reads
/// and checks the files.
///
/// # Errors
/// [`ServiceError::Tls`] naming the field and file that cannot be used.
pub fn tls_server(service: &ServiceConfig) -> Result<tonic::transport::Server, ServiceError> {
    Ok(pegmarl_proto::tls::server_builder(
        "service.tls",
        service.tls.server_files(),
    )?)
}

/// Builds the service from `settings` and `demos`, binds `settings.service.bind` and serves
/// until `shutdown` resolves (see [`serve`]).
pub async fn run(
    settings: ServiceSettings,
    demos: DemoSet,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServiceError> {
    let listener = TcpListener::bind(&settings.service.bind)
        .await
        .map_err(|e| ServiceError::Transport(format!("bind {}: {e}", settings.service.bind)))?;
    serve(Discriminator::new(settings, demos)?, listener, shutdown).await
}

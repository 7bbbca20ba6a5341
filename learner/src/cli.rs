//! The learner's command line, shared by the `pegmarl-learner` binary and `pegmarl learner`.

use crate::run::LearnerOptions;
use pegmarl_core::config::{RunConfig, ValidConfig};
use std::future::Future;
use std::path::PathBuf;

/// PegMARL MAPPO learner: receives trajectory chunks from the actors over iceoryx2, asks the
/// discriminator service for shaped rewards (unless mode = mappo), updates every agent's
/// policy and critic, and publishes the new weights.
#[derive(Debug, Clone, clap::Args)]
pub struct LearnerArgs {
    /// Run configuration (TOML). Without it the defaults are used.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run directory for config.toml, metrics.csv/jsonl and checkpoints/.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Discriminator service endpoint, e.g. http://127.0.0.1:50051 (required unless mode = mappo).
    #[arg(long)]
    pub discriminator: Option<String>,
    /// Continue from `<run-dir>/checkpoints/learner.ckpt`.
    #[arg(long)]
    pub resume: bool,
    /// Print every metrics row as one JSON line on stdout.
    #[arg(long)]
    pub progress_json: bool,
    /// Print the final counters as one JSON object on stdout when stopping.
    #[arg(long)]
    pub report_json: bool,
    /// Also serve actors on other hosts over gRPC on this address (overrides
    /// transport.grpc_bind; loopback only unless [transport.grpc_tls] has a certificate or
    /// --grpc-allow-insecure-bind is given).
    #[arg(long)]
    pub grpc_bind: Option<String>,
    /// Write the gRPC ingest's bound address (`ip:port`, one line) to this file once it serves:
    /// with `--grpc-bind 127.0.0.1:0` the system picks a free port and actors read it here.
    #[arg(long)]
    pub grpc_addr_file: Option<PathBuf>,
    /// Allow a non-loopback --grpc-bind without TLS (trusted networks only).
    #[arg(long)]
    pub grpc_allow_insecure_bind: bool,
    /// Serve the gRPC ingest without a token when transport.grpc_token is unset: any client
    /// that reaches it may push chunks and read the policy. Without this flag the learner
    /// makes a token for the run (`grpc.token` in the run directory, owner-only) and requires
    /// it; actors read it with `pegmarl actor --grpc-token-file`.
    #[arg(long)]
    pub grpc_allow_unauthenticated: bool,
    /// Set by the `pegmarl train` launcher, which holds the run directory's lock itself.
    #[arg(long, hide = true)]
    pub run_dir_locked_by_launcher: bool,
}

/// Loads the config and runs the learner until done or `shutdown`.
pub async fn run_cli(args: LearnerArgs, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let config = ValidConfig::resolve(args.config.as_deref(), RunConfig::default, |config| {
        if let Some(bind) = &args.grpc_bind {
            config.transport.grpc_bind = Some(bind.clone());
        }
        if args.grpc_allow_insecure_bind {
            config.transport.grpc_allow_insecure_bind = true;
        }
        if args.grpc_allow_unauthenticated {
            config.transport.grpc_allow_unauthenticated = true;
        }
        Ok(())
    })?;
    let options = LearnerOptions {
        run_dir: args.run_dir,
        discriminator: args.discriminator,
        resume: args.resume,
        progress_json: args.progress_json,
        run_dir_locked: args.run_dir_locked_by_launcher,
        grpc_addr_file: args.grpc_addr_file,
    };
    let report = crate::run(config, options, shutdown).await?;
    if args.report_json {
        let mut line = serde_json::to_value(&report).expect("the report serialises");
        line["report"] = "learner".into();
        line["rss_peak_mib"] = pegmarl_core::process::own_peak_rss_mib().into();
        println!("{line}");
    }
    Ok(())
}

//! The discriminator service's command line, shared by the `pegmarl-discriminator` binary and
//! `pegmarl discriminator`: loads the config and demonstrations and serves until shutdown.
//! SIGINT/SIGTERM stop the server gracefully and, when a checkpoint directory is configured,
//! write a checkpoint that the next start restores.

use crate::{Discriminator, ServiceSettings, serve_with};
use anyhow::Context;
use pegmarl_core::config::{RunConfig, ValidConfig};
use pegmarl_core::demo::{DemoSet, bfs_demo_set, read_demo_set};
use std::future::Future;
use std::path::PathBuf;

/// Serve per-agent behavior and transition discriminators and shaped rewards over gRPC.
#[derive(Debug, Clone, clap::Args)]
pub struct DiscriminatorArgs {
    /// Run config (TOML); its `scenario`, `mode`, `seed`, `[discriminator]` and `[service]` apply.
    /// Defaults apply without one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Demonstration directory (docs/DEMONSTRATIONS.md). Overrides the config's `demos`.
    #[arg(long, conflicts_with = "bfs_demos")]
    pub demos: Option<PathBuf>,
    /// Generate BFS-expert demonstrations for this gridworld scenario instead of reading a
    /// directory (also sets the scenario).
    #[arg(long)]
    pub bfs_demos: Option<String>,
    /// Episodes per agent for --bfs-demos.
    #[arg(long, default_value_t = 20)]
    pub bfs_episodes: usize,
    /// Listen address, overriding `service.bind` (use port 0 for a free port).
    #[arg(long)]
    pub bind: Option<String>,
    /// TLS certificate chain (PEM), overriding `service.tls.cert`; needs --tls-key.
    #[arg(long, requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM), overriding `service.tls.key`; needs --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Checkpoint directory, overriding `service.checkpoint_dir`.
    #[arg(long)]
    pub checkpoint_dir: Option<PathBuf>,
    /// Write the bound address (`ip:port`) to this file once listening.
    #[arg(long)]
    pub addr_file: Option<PathBuf>,
    /// Print the bound address (`ip:port`) as one line on stdout once listening (logs go to
    /// stderr), so a launcher can read it from a pipe without polling.
    #[arg(long)]
    pub print_addr: bool,
}

fn load(args: &DiscriminatorArgs) -> anyhow::Result<(ServiceSettings, DemoSet)> {
    // Command-line overrides pass the same checks as the file, once, together with it.
    let config = ValidConfig::resolve(args.config.as_deref(), RunConfig::default, |config| {
        if let Some(bind) = &args.bind {
            config.service.bind.clone_from(bind);
        }
        if let Some(dir) = &args.checkpoint_dir {
            config.service.checkpoint_dir = Some(dir.clone());
        }
        if let (Some(cert), Some(key)) = (&args.tls_cert, &args.tls_key) {
            config.service.tls.cert = Some(cert.clone());
            config.service.tls.key = Some(key.clone());
        }
        if let Some(scenario) = &args.bfs_demos {
            config.scenario.clone_from(scenario);
        }
        Ok(())
    })
    .context("invalid settings after command-line overrides")?;
    let demos = match (
        &args.bfs_demos,
        args.demos.as_ref().or(config.demos.as_ref()),
    ) {
        (Some(scenario), _) => bfs_demo_set(scenario, args.bfs_episodes, config.seed)
            .with_context(|| format!("generating BFS demonstrations for `{scenario}`"))?,
        (None, Some(dir)) => read_demo_set(dir)?,
        (None, None) => anyhow::bail!(
            "no demonstrations: pass --demos DIR or --bfs-demos SCENARIO, or set `demos` in the config"
        ),
    };
    Ok((ServiceSettings::from_run_config(&config), demos))
}

/// Loads settings and demonstrations, binds and serves until `shutdown` resolves.
pub async fn run_cli(
    args: DiscriminatorArgs,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let (settings, demos) = load(&args)?;
    // Bad TLS files fail the start before the address is announced.
    let server = crate::tls_server(&settings.service)?;
    let bind = settings.service.bind.clone();
    let discriminator = Discriminator::new(settings, demos)?;
    let listener = tokio::net::TcpListener::bind(&bind)
        .await
        .with_context(|| format!("binding {bind}"))?;
    let addr = listener.local_addr()?;
    if let Some(path) = &args.addr_file {
        pegmarl_core::atomic_file::write_addr_file(path, addr)?;
    }
    if args.print_addr {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        writeln!(out, "{addr}")?;
        out.flush()?;
    }
    serve_with(server, discriminator, listener, shutdown).await?;
    Ok(())
}

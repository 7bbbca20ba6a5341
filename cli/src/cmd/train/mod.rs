//! `pegmarl train`: launches the discriminator service, the learner and N actors as local
//! processes (this same executable, with the `discriminator`, `learner` and `actor`
//! subcommands), shows progress, stops everything cleanly on Ctrl-C or when the learner is
//! done, and leaves a complete run directory.

mod children;
mod launch;
mod supervise;

pub use launch::launch;

use anyhow::{Context, bail};
use clap::Args;
use pegmarl_core::config::{ConfigError, ResumeMismatch, RunConfig, ValidConfig};
use pegmarl_core::mode::Mode;
use std::path::PathBuf;

/// Arguments of `pegmarl train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Scenario, e.g. lava-2, lava-4, door-easy, door-hard, coopnav-wall (ignored with --config).
    /// Default `lava-2`.
    #[arg(long)]
    scenario: Option<String>,
    /// Algorithm: mappo, magail, dm2 or pegmarl (ignored with --config). Default `pegmarl`.
    #[arg(long)]
    mode: Option<Mode>,
    /// Run configuration (TOML); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of actor processes (`actors.count`). Each iteration's batch is
    /// `actors.chunks_per_iteration` chunks, by default one per actor; on a resume the batch
    /// keeps the run's chunks and this changes only how many actors collect them.
    #[arg(long)]
    actors: Option<u32>,
    /// Demonstration directory; without it gridworld scenarios use BFS-expert demonstrations
    /// generated on the fly.
    #[arg(long)]
    demos: Option<PathBuf>,
    /// Total environment steps (`total_env_steps`). The environment variable
    /// PEGMARL_MAX_STEPS caps it, and PEGMARL_MAX_EPISODES every command's --episodes: the
    /// documented way to shorten a command line for a check (scripts/check_docs.sh).
    #[arg(long)]
    steps: Option<u64>,
    /// Master seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override one config field, `KEY=VALUE` with a dotted key and a TOML value (repeatable;
    /// applied after the file or preset and the flags above, then validated), e.g.
    /// `--set discriminator.eta=0.02 --set discriminator.reward_form=logit`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Run directory (created); holds config.toml, metrics.csv, checkpoints/, logs/, plots.
    #[arg(long)]
    run_dir: PathBuf,
    /// Continue a run from its checkpoints (same run directory), with the run's own
    /// config.toml: `--steps` may extend `total_env_steps` and `--actors` change how many
    /// actors collect the same batch; any other flag that would change the config is refused,
    /// naming the field.
    #[arg(long)]
    resume: bool,
    /// No progress bar (e.g. in scripts); progress is still logged.
    #[arg(long)]
    no_progress: bool,
    /// Of the actors, how many reach the learner over its gRPC ingest service (on loopback)
    /// instead of shared memory, as actors on other hosts do.
    #[arg(long, default_value_t = 0)]
    grpc_actors: u32,
    /// Print the run's summary (summary.json) as one JSON object at the end, instead of the
    /// line that says what the run reached and where its plots are.
    #[arg(long)]
    json: bool,
}

/// The run's resolved config: file or preset, then the command-line overrides, with a run id
/// of its own (unless `--set transport.run_id=…`) so concurrent runs never share shared memory. A resumed run
/// takes its own `config.toml` instead ([`resolve_resumed`]).
fn resolve_config(args: &TrainArgs) -> anyhow::Result<ValidConfig> {
    let stored = args.run_dir.join("config.toml");
    if args.resume && stored.exists() {
        return resolve_resumed(args, &stored);
    }
    let scenario = args.scenario.as_deref().unwrap_or("lava-2");
    let mode = args.mode.unwrap_or(Mode::Pegmarl);
    let preset = || RunConfig::preset(scenario, mode);
    let config = ValidConfig::resolve(args.config.as_deref(), preset, |config| {
        apply_flags(args, config)?;
        // The launcher starts every process of the run itself: the run gets an id of its own
        // (even from a preset file, whose id is for the processes started by hand from it),
        // unless the command line names one.
        let named = (args.overrides.iter()).any(|s| s.trim_start().starts_with("transport.run_id"));
        if !named {
            config.transport.run_id = own_run_id(&args.run_dir);
        }
        Ok(())
    })
    .context("resolved run configuration")?;
    pegmarl_core::env::scenario_spec(&config.scenario)?;
    Ok(config)
}

/// `--actors`, `--steps`, `--seed`, `--demos` and every `--set`, onto `config`.
fn apply_flags(args: &TrainArgs, config: &mut RunConfig) -> Result<(), ConfigError> {
    if let Some(a) = args.actors {
        config.actors.count = a;
    }
    if let Some(s) = args.steps {
        config.total_env_steps = s;
    }
    if let Some(s) = args.seed {
        config.seed = s;
    }
    if let Some(d) = &args.demos {
        config.demos = Some(d.clone());
    }
    for assignment in &args.overrides {
        config.set(assignment)?;
    }
    Ok(())
}

/// A resumed run's config: its own `config.toml` (`stored`), with the command line applied on
/// top only to check it. A resumed run is the same run: `--steps` may extend
/// `total_env_steps`, `--actors` may change how many actors collect the same batch, and
/// anything else that differs (`--config`, `--scenario`, `--mode`, `--seed`, `--demos`,
/// `--set`) is refused, naming the field.
fn resolve_resumed(args: &TrainArgs, stored: &std::path::Path) -> anyhow::Result<ValidConfig> {
    let own = RunConfig::load(stored)
        .with_context(|| format!("reading the run's own config {}", stored.display()))?;
    let mut requested = ValidConfig::resolve(
        args.config.as_deref(),
        || own.clone(),
        |config| {
            if let Some(s) = &args.scenario {
                config.scenario = s.clone();
            }
            if let Some(m) = args.mode {
                config.mode = m;
            }
            apply_flags(args, config)
        },
    )
    .context("resolved run configuration")?
    .into_inner();
    // `--actors` on a resume changes how many actors collect the batch, not the batch: its
    // chunk count stays the run's unless `actors.chunks_per_iteration` is set (and refused).
    if requested.actors.chunks_per_iteration == 0
        && requested.actors.chunks() != own.actors.chunks()
    {
        requested.actors.chunks_per_iteration = own.actors.chunks();
    }
    // The run's identity stays its own whatever a --config file says.
    match own.resume_mismatch(&requested, &["transport.run_id", "transport.prefix"]) {
        None => {}
        Some(ResumeMismatch::Field(d)) => bail!(
            "--resume continues the run in {} with its own config.toml: `{}` would change from {} to {}; only --steps (to extend total_env_steps) and --actors may change. Start a new run directory for another config",
            args.run_dir.display(),
            d.field,
            d.left,
            d.right
        ),
        Some(ResumeMismatch::Shorter { own, requested }) => bail!(
            "--steps {requested} would shorten the run in {} (total_env_steps = {own}); a resumed run can only be extended",
            args.run_dir.display()
        ),
    }
    let config = RunConfig {
        total_env_steps: requested.total_env_steps,
        actors: requested.actors,
        ..own
    };
    Ok(ValidConfig::new(config)?)
}

/// A run id of the run directory's name and this process's id, so that concurrent runs never
/// share shared memory.
fn own_run_id(run_dir: &std::path::Path) -> String {
    let stem: String = run_dir
        .file_name()
        .map(|n| {
            n.to_string_lossy()
                .chars()
                .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
                .take(40)
                .collect()
        })
        .unwrap_or_default();
    format!(
        "{}-{}",
        if stem.is_empty() { "run" } else { &stem },
        std::process::id()
    )
}

/// Runs `pegmarl train`.
pub async fn run(args: TrainArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args)?;
    let run_dir = &args.run_dir;
    if !args.resume && run_dir.join("metrics.csv").exists() {
        bail!(
            "run directory {} already holds a run (metrics.csv); pass --resume to continue it or choose a new directory",
            run_dir.display()
        );
    }
    let started = std::time::Instant::now();
    let summary = launch(
        &config,
        run_dir,
        args.resume,
        !args.no_progress,
        args.grpc_actors,
    )
    .await?;
    crate::cmd::plot::plot_run(run_dir, &config)?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!(
            "{}",
            outcome_line(run_dir, started.elapsed().as_secs_f64())?
        );
    }
    Ok(())
}

/// Iterations the end-of-run line averages the return and success rate over (the "final"
/// figures of docs/RESULTS.md).
const FINAL_ITERATIONS: usize = 10;

/// What a finished run reached, in one line: env steps, this launch's wall time, the mean
/// return and success rate of its last [`FINAL_ITERATIONS`] iterations, and its files.
fn outcome_line(run_dir: &std::path::Path, wall_s: f64) -> anyhow::Result<String> {
    use crate::cmd::plot::{read_metrics, tail_mean};
    let [returns, success] = read_metrics(run_dir, ["mean_return", "success_rate"])?;
    let steps = returns.last().map_or(0.0, |p| p.0);
    let last_mean = |points: &[(f64, f64)]| tail_mean(points, FINAL_ITERATIONS);
    let figure = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map_or("—".to_owned(), f);
    let d = run_dir.display();
    Ok(format!(
        "trained {steps:.0} env steps in {wall_s:.1} s: mean return {}, success {} (last {FINAL_ITERATIONS} iterations); plots {d}/learning_curve.png, {d}/success_rate.png; metrics {d}/metrics.csv; summary {d}/summary.json (--json prints it)",
        figure(last_mean(&returns), &|r| format!("{r:.2}")),
        figure(last_mean(&success), &|s| format!("{:.0} %", 100.0 * s)),
    ))
}

//! One training run as local processes, step by step: write the run's config → start the
//! discriminator service (not for mappo) → the learner → the actors → follow the learner's
//! progress lines until it exits or Ctrl-C, starting again an actor or the service that dies
//! (supervise.rs) → stop the actors and the service → write `summary.json`.

use super::children::{Proc, RunFiles, log_tail, read_address, read_grpc_url};
use super::supervise::{Supervised, Supervisor};
use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pegmarl_core::config::{RunConfig, ValidConfig};
use pegmarl_learner::metrics::IterationMetrics;
use std::path::Path;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader, Lines};
use tokio::process::ChildStdout;

/// How long a child may take to announce its address.
const ANNOUNCE_PATIENCE: Duration = Duration::from_secs(60);

/// How long a child may take to stop after SIGINT before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(30);

/// How long actors may take to exit on their own after a learner that finished its budget.
const ACTOR_EXIT_PATIENCE: Duration = Duration::from_secs(10);

/// Starts the discriminator service (unless mode = mappo), the learner and
/// `config.actors.count` actors as processes of this executable on `config` (already resolved:
/// its run id and iceoryx2 prefix are the run's own), follows the learner's progress until it
/// is done or Ctrl-C, stops everything and writes `summary.json` into `run_dir`. Returns the
/// summary (learner and actor reports). `pegmarl train` and `pegmarl bench train` both launch
/// runs through here. The last `grpc_actors` actors reach the learner over its gRPC ingest
/// service on loopback instead of shared memory (the route of actors on other hosts).
pub async fn launch(
    config: &ValidConfig,
    run_dir: &Path,
    resume: bool,
    show_progress: bool,
    grpc_actors: u32,
) -> anyhow::Result<serde_json::Value> {
    if grpc_actors > config.actors.count {
        bail!(
            "--grpc-actors {grpc_actors} exceeds actors.count = {}",
            config.actors.count
        );
    }
    // Before anything is written: a second launcher or learner on a live run is refused here.
    let _lock = pegmarl_learner::run_lock::RunDirLock::acquire(run_dir, "pegmarl train")?;
    let files = RunFiles::prepare(config, run_dir)?;
    let discriminator = start_discriminator(&files, config, run_dir).await?;
    let endpoint = discriminator.as_ref().map(|(_, e)| e.clone());
    let (mut learner, mut lines) =
        start_learner(&files, run_dir, endpoint, resume, grpc_actors > 0)?;
    // The learner announces its gRPC address before it publishes the first weights.
    let learner_grpc = if grpc_actors > 0 {
        Some(read_grpc_url(&mut lines, &files.logs, ANNOUNCE_PATIENCE).await?)
    } else {
        None
    };
    let mut supervisor = Supervisor {
        actors: start_actors(
            &files,
            config,
            learner_grpc.as_deref(),
            grpc_actors,
            run_dir,
        )?,
        discriminator: discriminator.map(|(d, _)| d),
        first_backoff: super::supervise::FIRST_BACKOFF,
    };
    tracing::info!(run_dir = %run_dir.display(), scenario = %config.scenario, mode = %config.mode, actors = config.actors.count, "training started");

    let mut run = Following {
        learner: &mut learner,
        lines: &mut lines,
        supervisor: &mut supervisor,
        files: &files,
    };
    let progress = run.follow(config, show_progress).await?;
    let status = learner
        .child
        .wait()
        .await
        .context("waiting for the learner")?;
    // A learner that finished its budget published its last weights, on which actors exit.
    let finished = status.success() && !progress.interrupted;
    let restarts = supervisor.restarts();
    let actor_reports = stop_actors(supervisor.actors, finished).await;
    // Its peak so far is its peak: the shutdown checkpoint allocates little.
    let discriminator_rss = supervisor
        .discriminator
        .as_ref()
        .and_then(|d| d.proc.child.id())
        .and_then(pegmarl_core::process::peak_rss_mib);
    if let Some(d) = supervisor.discriminator {
        d.proc.stop(STOP_GRACE).await?;
    }
    release_shared_memory(config);
    if let Some(reason) = progress.gave_up {
        return Err(reason);
    }
    if !status.success() {
        bail!(
            "the learner exited with {status}: {}",
            log_tail(&files.logs, "learner")
        );
    }
    let reports = Reports {
        actors: actor_reports,
        discriminator_rss_peak_mib: discriminator_rss,
    };
    write_summary(run_dir, resume, progress, reports, restarts)
}

/// What the children said (or what was read of them) when they stopped.
struct Reports {
    /// The actors' JSON reports.
    actors: Vec<serde_json::Value>,
    /// The discriminator service's peak resident set, read just before it was stopped.
    discriminator_rss_peak_mib: Option<f64>,
}

/// Removes what the run's processes (all ended now) left in shared memory under its prefix —
/// dead nodes' resources and, when no other process uses the prefix, iceoryx2's per-prefix
/// management segment — so runs leave nothing in /dev/shm.
fn release_shared_memory(config: &RunConfig) {
    pegmarl_transport::release_if_last(&config.transport);
}

/// The discriminator service on an ephemeral loopback port, with its checkpoints in the run
/// directory, and the endpoint the learner connects to; `None` for mappo.
/// It is supervised with its bound address: started again, it listens where the learner
/// reconnects.
async fn start_discriminator(
    files: &RunFiles,
    config: &RunConfig,
    run_dir: &Path,
) -> anyhow::Result<Option<(Supervised, String)>> {
    if !config.mode.uses_discriminator() {
        return Ok(None);
    }
    let mut args = vec![
        "--bind".to_owned(),
        "127.0.0.1:0".into(),
        "--print-addr".into(),
        "--checkpoint-dir".into(),
        pegmarl_discriminator::persist::run_checkpoint_dir(run_dir)
            .display()
            .to_string(),
    ];
    match &config.demos {
        Some(d) => args.extend(["--demos".to_owned(), d.display().to_string()]),
        None => args.extend(["--bfs-demos".to_owned(), config.scenario.clone()]),
    }
    let mut p = files.spawn("discriminator", "discriminator", args.clone())?;
    let addr = read_address(&mut p, &files.logs, ANNOUNCE_PATIENCE).await?;
    args[1] = addr.clone();
    Ok(Some((
        Supervised::new(p, "discriminator", args),
        format!("http://{addr}"),
    )))
}

/// The learner, printing its metrics rows and final report as JSON lines (read by
/// [`follow_progress`]); with `grpc`, serving its ingest on an ephemeral loopback port.
fn start_learner(
    files: &RunFiles,
    run_dir: &Path,
    endpoint: Option<String>,
    resume: bool,
    grpc: bool,
) -> anyhow::Result<(Proc, Lines<BufReader<ChildStdout>>)> {
    let mut args = vec![
        "--run-dir".to_owned(),
        run_dir.display().to_string(),
        "--progress-json".into(),
        "--report-json".into(),
        "--run-dir-locked-by-launcher".into(),
    ];
    if let Some(e) = endpoint {
        args.extend(["--discriminator".to_owned(), e]);
    }
    if resume {
        args.push("--resume".into());
    }
    if grpc {
        args.extend(["--grpc-bind".to_owned(), "127.0.0.1:0".into()]);
    }
    let mut learner = files.spawn("learner", "learner", args)?;
    let stdout = learner.child.stdout.take().context("learner stdout")?;
    Ok((learner, BufReader::new(stdout).lines()))
}

/// The actors `0..actors.count` (they wait for the learner's first weights); the last
/// `grpc_actors` ids take the gRPC route to `learner_grpc`, with the run's ingest token (the
/// learner wrote `grpc.token` before it served) unless the config names one or serves without.
fn start_actors(
    files: &RunFiles,
    config: &RunConfig,
    learner_grpc: Option<&str>,
    grpc_actors: u32,
    run_dir: &Path,
) -> anyhow::Result<Vec<Supervised>> {
    let transport = &config.transport;
    let token_file = (transport.grpc_token.is_none() && !transport.grpc_allow_unauthenticated)
        .then(|| pegmarl_learner::ingest_token::token_file(run_dir));
    (0..config.actors.count)
        .map(|id| {
            let mut args = vec![
                "--actor-id".to_owned(),
                id.to_string(),
                "--report-json".into(),
            ];
            if let Some(url) = learner_grpc
                && id >= config.actors.count - grpc_actors
            {
                args.extend(["--learner-grpc".to_owned(), url.to_owned()]);
                if let Some(file) = &token_file {
                    args.extend(["--grpc-token-file".to_owned(), file.display().to_string()]);
                }
            }
            let proc = files.spawn(&format!("actor-{id}"), "actor", args.clone())?;
            Ok(Supervised::new(proc, "actor", args))
        })
        .collect()
}

/// How following the learner ended.
struct Progress {
    /// The learner's `--report-json` line, if it printed one.
    report: Option<String>,
    /// Ctrl-C was pressed, or a child kept dying.
    interrupted: bool,
    /// Why the launcher stopped the run: a child that kept dying.
    gave_up: Option<anyhow::Error>,
}

/// The learner being followed and the children kept running meanwhile.
struct Following<'a> {
    learner: &'a mut Proc,
    lines: &'a mut Lines<BufReader<ChildStdout>>,
    supervisor: &'a mut Supervisor,
    files: &'a RunFiles,
}

impl Following<'_> {
    /// Shows the learner's metrics rows on a progress bar until its stdout closes (and, without
    /// a bar, logs them); starts again a child that dies; Ctrl-C, or a child that keeps dying,
    /// stops the learner (it writes a checkpoint), after which the others are stopped.
    async fn follow(
        &mut self,
        config: &RunConfig,
        show_progress: bool,
    ) -> anyhow::Result<Progress> {
        let bar = progress_bar(config.total_env_steps, show_progress);
        let mut progress = Progress {
            report: None,
            interrupted: false,
            gave_up: None,
        };
        let ctrl_c = pegmarl_core::process::shutdown_signal();
        tokio::pin!(ctrl_c);
        loop {
            tokio::select! {
                line = self.lines.next_line() => match line? {
                    Some(line) => self.show(&line, &bar, &mut progress),
                    None => break,
                },
                death = self.supervisor.next_death(), if !progress.interrupted => {
                    let say = |line: &str| bar.println(line);
                    if let Err(reason) = self.supervisor.restart(death, self.files, say).await {
                        bar.println(format!("{reason:#}"));
                        progress.gave_up = Some(reason);
                        progress.interrupted = true;
                        self.learner.interrupt();
                    }
                }
                () = &mut ctrl_c, if !progress.interrupted => {
                    progress.interrupted = true;
                    bar.println("interrupted: stopping the learner (it writes a checkpoint), then actors and service");
                    self.learner.interrupt();
                }
            }
        }
        bar.finish();
        Ok(progress)
    }

    /// One line of the learner's stdout: a metrics row moves the bar, the report is kept.
    fn show(&self, line: &str, bar: &ProgressBar, progress: &mut Progress) {
        if let Ok(row) = serde_json::from_str::<IterationMetrics>(line) {
            let restarts: u32 = self.supervisor.restarts().values().sum();
            bar.set_position(row.env_steps);
            bar.set_message(format!(
                "return {:.2}  success {:.2}  {:.0} steps/s{}",
                row.mean_return,
                row.success_rate,
                row.env_steps_per_s,
                if restarts > 0 {
                    format!("  restarts {restarts}")
                } else {
                    String::new()
                }
            ));
            if bar.is_hidden() {
                tracing::info!(
                    iteration = row.iteration,
                    env_steps = row.env_steps,
                    mean_return = row.mean_return,
                    success_rate = row.success_rate,
                    restarts,
                    "iteration"
                );
            }
        } else if line.contains("\"report\":\"learner\"") {
            progress.report = Some(line.to_owned());
        }
    }
}

/// A bar over the run's step budget (hidden with `--no-progress`).
fn progress_bar(total_env_steps: u64, show: bool) -> ProgressBar {
    let bar = if show {
        ProgressBar::new(total_env_steps)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar
}

/// Stops every actor (SIGINT, then a kill after the grace period) — after the run `finished`,
/// only those that did not exit on their own; their JSON reports.
async fn stop_actors(actors: Vec<Supervised>, finished: bool) -> Vec<serde_json::Value> {
    let patience = if finished {
        ACTOR_EXIT_PATIENCE
    } else {
        Duration::ZERO
    };
    let mut reports = Vec::new();
    for a in actors.into_iter().map(|s| s.proc) {
        let name = a.name.clone();
        match a.finish(patience, STOP_GRACE).await {
            Ok(out) => reports.extend(
                out.lines()
                    .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()),
            ),
            Err(e) => tracing::warn!(actor = %name, error = %e, "actor did not stop cleanly"),
        }
    }
    reports
}

/// `summary.json`: the learner's and the actors' reports (each with its process's peak resident
/// set, as are the service's and the launcher's), and whether Ctrl-C stopped the run.
/// A resumed run keeps every segment: `segments` lists each launch's reports (oldest first),
/// `whole_run` sums the chunk counters over them and takes the final iteration and env steps;
/// the top-level reports are this segment's.
fn write_summary(
    run_dir: &Path,
    resume: bool,
    progress: Progress,
    reports: Reports,
    restarts: std::collections::BTreeMap<String, u32>,
) -> anyhow::Result<serde_json::Value> {
    let learner_report: serde_json::Value = progress
        .report
        .as_deref()
        .map(serde_json::from_str)
        .transpose()?
        .unwrap_or(serde_json::Value::Null);
    let segment = serde_json::json!({
        "learner": learner_report,
        "actors": reports.actors,
        "discriminator": { "rss_peak_mib": reports.discriminator_rss_peak_mib },
        "launcher": { "rss_peak_mib": pegmarl_core::process::own_peak_rss_mib() },
        "interrupted": progress.interrupted,
        "restarts": restarts,
    });
    let path = run_dir.join("summary.json");
    let mut segments = if resume {
        earlier_segments(&path)?
    } else {
        Vec::new()
    };
    segments.push(segment.clone());
    let mut summary = segment;
    summary["whole_run"] = whole_run(&segments);
    summary["segments"] = serde_json::Value::Array(segments);
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)?;
    Ok(summary)
}

/// The segments an earlier `summary.json` holds (a file from before segments were kept is
/// one segment); none without a file.
fn earlier_segments(path: &Path) -> anyhow::Result<Vec<serde_json::Value>> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut earlier: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not valid JSON", path.display()))?;
    Ok(
        match earlier.get_mut("segments").map(serde_json::Value::take) {
            Some(serde_json::Value::Array(segments)) => segments,
            _ => vec![earlier],
        },
    )
}

/// Whole-run totals of `segments`: chunk counters summed, the last segment's iteration and
/// env steps (the learner's counters continue across a resume).
fn whole_run(segments: &[serde_json::Value]) -> serde_json::Value {
    let sum = |key: &str| -> u64 {
        segments
            .iter()
            .filter_map(|s| s["learner"][key].as_u64())
            .sum()
    };
    let last = segments.last().map(|s| &s["learner"]);
    serde_json::json!({
        "segments": segments.len(),
        "iterations": last.and_then(|l| l["iterations"].as_u64()),
        "env_steps": last.and_then(|l| l["env_steps"].as_u64()),
        "chunks_received": sum("chunks_received"),
        "chunks_accepted": sum("chunks_accepted"),
        "chunks_used": sum("chunks_used"),
        "interrupted_segments": segments.iter().filter(|s| s["interrupted"] == true).count(),
    })
}

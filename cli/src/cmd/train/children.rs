//! The run's child processes: spawning this executable with a subcommand and a log file,
//! stopping it with SIGINT and a grace period, and reading what it announces on stdout (the
//! discriminator's address, the learner's gRPC URL) or quoting its log in an error.

use anyhow::{Context, bail};
use pegmarl_core::config::RunConfig;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

/// A spawned child process with a name for messages.
pub(super) struct Proc {
    pub(super) name: String,
    pub(super) child: Child,
}

impl Proc {
    pub(super) fn interrupt(&self) {
        if let Some(pid) = self.child.id() {
            // SAFETY: kill(2) with a pid we spawned and a valid signal number.
            unsafe {
                libc::kill(pid as libc::pid_t, libc::SIGINT);
            }
        }
    }

    /// Waits up to `patience` for the child to exit on its own (an actor does once the learner
    /// published a finished run's last weights), then stops it like [`Proc::stop`] (a child
    /// that has exited is not signalled again).
    pub(super) async fn finish(
        mut self,
        patience: Duration,
        grace: Duration,
    ) -> anyhow::Result<String> {
        let _ = tokio::time::timeout(patience, self.child.wait()).await;
        self.stop(grace).await
    }

    pub(super) async fn stop(mut self, grace: Duration) -> anyhow::Result<String> {
        self.interrupt();
        match tokio::time::timeout(grace, self.child.wait()).await {
            Ok(status) => {
                let status = status.with_context(|| format!("waiting for {}", self.name))?;
                if !status.success() {
                    bail!("{} exited with {status}", self.name);
                }
            }
            Err(_) => {
                self.child.kill().await.ok();
                bail!(
                    "{} did not stop within {grace:?} after SIGINT and was killed",
                    self.name
                );
            }
        }
        let mut out = String::new();
        if let Some(mut stdout) = self.child.stdout.take() {
            use tokio::io::AsyncReadExt;
            stdout.read_to_string(&mut out).await.ok();
        }
        Ok(out)
    }
}

/// What every child of the run is started with: this executable, the run's config file and
/// the directory of their logs.
pub(super) struct RunFiles {
    exe: PathBuf,
    config: String,
    pub(super) logs: PathBuf,
}

impl RunFiles {
    /// Creates `run_dir/logs/` and writes the run's `config.toml`.
    pub(super) fn prepare(config: &RunConfig, run_dir: &Path) -> anyhow::Result<RunFiles> {
        let logs = run_dir.join("logs");
        std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        let config_path = run_dir.join("config.toml");
        config
            .write_toml(&config_path)
            .with_context(|| format!("writing {}", config_path.display()))?;
        Ok(RunFiles {
            exe: std::env::current_exe().context("locating the pegmarl executable")?,
            config: config_path.display().to_string(),
            logs,
        })
    }

    /// Files for children of another executable (tests).
    #[cfg(test)]
    pub(super) fn with_exe(exe: PathBuf, config: String, logs: PathBuf) -> RunFiles {
        RunFiles { exe, config, logs }
    }

    /// Spawns `subcommand --config <config.toml> <args>` with its stdout piped and stderr in
    /// `logs/<name>.log`.
    pub(super) fn spawn(
        &self,
        name: &str,
        subcommand: &str,
        args: Vec<String>,
    ) -> anyhow::Result<Proc> {
        let mut all = vec![
            subcommand.to_owned(),
            "--config".into(),
            self.config.clone(),
        ];
        all.extend(args);
        spawn(&self.exe, name, &all, &self.logs)
    }
}

/// First words of the line that starts each launch's part of a child's log: a resumed run
/// appends to its logs, so the log that explained an earlier failure is kept.
pub(super) const SEGMENT_MARKER: &str = "=== pegmarl train: ";

/// Starts `exe args` with stdout piped (the launcher reads what a child announces) and stderr
/// appended to `logs/<name>.log`, after a segment marker line.
pub(super) fn spawn(exe: &Path, name: &str, args: &[String], logs: &Path) -> anyhow::Result<Proc> {
    use std::io::Write;
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(logs.join(format!("{name}.log")))
        .with_context(|| format!("opening the log file of {name} in {}", logs.display()))?;
    let now = pegmarl_core::process::unix_seconds() as u64;
    writeln!(
        log,
        "{SEGMENT_MARKER}{name} started at unix time {now} by launcher pid {} ===",
        std::process::id()
    )
    .with_context(|| format!("writing the log file of {name} in {}", logs.display()))?;
    let child = Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(log))
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("starting {name}"))?;
    tracing::info!(child = name, pid = child.id(), "started");
    Ok(Proc {
        name: name.to_owned(),
        child,
    })
}

/// What to quote from a child's log in an error: its `Error:` report (without the
/// backtrace a `RUST_BACKTRACE` environment adds), or else its last lines.
pub(super) fn log_tail(logs: &Path, name: &str) -> String {
    let path = logs.join(format!("{name}.log"));
    let text = std::fs::read_to_string(&path).unwrap_or_default();
    // This launch's part only: an earlier segment's error is not this one's.
    let lines: Vec<&str> = text.lines().collect();
    let start = lines
        .iter()
        .rposition(|l| l.starts_with(SEGMENT_MARKER))
        .map_or(0, |i| i + 1);
    let lines = &lines[start..];
    let quoted = match lines.iter().rposition(|l| l.starts_with("Error: ")) {
        Some(start) => lines[start..]
            .iter()
            .take_while(|l| !l.starts_with("Stack backtrace"))
            .copied()
            .collect::<Vec<_>>()
            .join("\n"),
        None => lines[lines.len().saturating_sub(5)..].join("\n"),
    };
    format!("{name} ({}):\n{}", path.display(), quoted.trim_end())
}

/// Reads the discriminator's bound address from the first line of its stdout (it prints it
/// once listening, `--print-addr`).
pub(super) async fn read_address(
    discriminator: &mut Proc,
    logs: &Path,
    patience: Duration,
) -> anyhow::Result<String> {
    let stdout = discriminator
        .child
        .stdout
        .take()
        .context("discriminator stdout")?;
    let mut lines = BufReader::new(stdout).lines();
    match tokio::time::timeout(patience, lines.next_line()).await {
        Ok(Ok(Some(line))) if !line.trim().is_empty() => Ok(line.trim().to_owned()),
        Ok(_) => {
            let _ = discriminator.child.wait().await;
            bail!(
                "the discriminator service exited before listening: {}",
                log_tail(logs, "discriminator")
            )
        }
        Err(_) => bail!(
            "the discriminator service did not listen within {patience:?}: {}",
            log_tail(logs, "discriminator")
        ),
    }
}

/// Reads the learner's stdout until its `{"grpc_addr": ...}` line; the URL actors connect to.
pub(super) async fn read_grpc_url(
    lines: &mut tokio::io::Lines<BufReader<tokio::process::ChildStdout>>,
    logs: &Path,
    patience: Duration,
) -> anyhow::Result<String> {
    let read = async {
        while let Some(line) = lines.next_line().await? {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&line)
                && let Some(addr) = v["grpc_addr"].as_str()
            {
                return Ok(Some(format!("http://{addr}")));
            }
        }
        Ok::<_, std::io::Error>(None)
    };
    match tokio::time::timeout(patience, read).await {
        Ok(Ok(Some(url))) => Ok(url),
        Ok(Ok(None)) => bail!(
            "the learner exited before serving grpc: {}",
            log_tail(logs, "learner")
        ),
        Ok(Err(e)) => Err(e).context("reading the learner's output"),
        Err(_) => bail!(
            "the learner did not serve grpc within {patience:?}: {}",
            log_tail(logs, "learner")
        ),
    }
}

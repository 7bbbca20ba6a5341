//! The launcher's supervision of its children while the learner runs: an actor or the
//! discriminator service that dies is started again after a backoff — an actor under its own
//! id (it takes the latest weights and rejoins), the service on the same address and from its
//! checkpoint (the learner's reconnect carries on) — and counted; one that keeps dying stops
//! the run with the reason. An actor that exits 0 saw the end of the run and is left alone.

use super::children::{Proc, RunFiles, log_tail, read_address};
use anyhow::bail;
use std::collections::BTreeMap;
use std::process::ExitStatus;
use std::time::Duration;

/// Restarts of one child after which the next death stops the run.
pub(super) const MAX_RESTARTS: u32 = 5;

/// Wait before the first restart of a child; doubled for each further one.
pub(super) const FIRST_BACKOFF: Duration = Duration::from_millis(250);

/// Longest wait before a restart.
const MAX_BACKOFF: Duration = Duration::from_secs(5);

/// How long a restarted service may take to listen again.
const RELISTEN_PATIENCE: Duration = Duration::from_secs(60);

/// One child the launcher keeps running, with what it was started with.
pub(super) struct Supervised {
    /// The running (or last) process.
    pub(super) proc: Proc,
    subcommand: &'static str,
    args: Vec<String>,
    /// Times it was started again.
    pub(super) restarts: u32,
    /// It exited 0 (an actor that saw the end of the run): not restarted.
    done: bool,
}

impl Supervised {
    /// A started child and how to start it again.
    pub(super) fn new(proc: Proc, subcommand: &'static str, args: Vec<String>) -> Self {
        Supervised {
            proc,
            subcommand,
            args,
            restarts: 0,
            done: false,
        }
    }
}

/// Which child died, and how.
pub(super) struct Death {
    /// Index into the actors, or `None` for the discriminator service.
    actor: Option<usize>,
    status: std::io::Result<ExitStatus>,
}

/// The actors and the discriminator service of one run, kept running.
pub(super) struct Supervisor {
    pub(super) actors: Vec<Supervised>,
    pub(super) discriminator: Option<Supervised>,
    /// [`FIRST_BACKOFF`], shorter in tests.
    pub(super) first_backoff: Duration,
}

impl Supervisor {
    /// The next child to exit (cancel-safe: `Child::wait` is); pending while none runs.
    pub(super) async fn next_death(&mut self) -> Death {
        let mut waits: Vec<_> = self
            .actors
            .iter_mut()
            .enumerate()
            .map(|(i, a)| (Some(i), a))
            .chain(self.discriminator.iter_mut().map(|d| (None, d)))
            .filter(|(_, s)| !s.done)
            .map(|(actor, s)| Box::pin(async move { (actor, s.proc.child.wait().await) }))
            .collect();
        if waits.is_empty() {
            return std::future::pending().await;
        }
        let ((actor, status), _, _) = futures::future::select_all(waits.iter_mut()).await;
        Death { actor, status }
    }

    /// Starts the dead child again (after its backoff) and says so; an error when it has died
    /// more than [`MAX_RESTARTS`] times, or could not be started. `say` shows a line to the
    /// user (the progress bar's).
    pub(super) async fn restart(
        &mut self,
        death: Death,
        files: &RunFiles,
        say: impl Fn(&str),
    ) -> anyhow::Result<()> {
        let child = match death.actor {
            Some(i) => &mut self.actors[i],
            None => self
                .discriminator
                .as_mut()
                .expect("a dead service is supervised"),
        };
        let name = child.proc.name.clone();
        let status = match death.status {
            Ok(s) if s.success() => {
                child.done = true;
                return Ok(());
            }
            Ok(s) => s.to_string(),
            Err(e) => format!("an unknown status ({e})"),
        };
        if child.restarts >= MAX_RESTARTS {
            bail!(
                "{name} died {} times (last: {status}); stopping the run: {}",
                child.restarts + 1,
                log_tail(&files.logs, &name)
            );
        }
        child.restarts += 1;
        let backoff = self
            .first_backoff
            .saturating_mul(1 << (child.restarts - 1).min(8))
            .min(MAX_BACKOFF);
        let line = format!(
            "{name} exited with {status}; starting it again in {backoff:?} (restart {} of at most {MAX_RESTARTS})",
            child.restarts
        );
        tracing::warn!(child = %name, %status, restarts = child.restarts, "{line}");
        say(&line);
        tokio::time::sleep(backoff).await;
        child.proc = files.spawn(&name, child.subcommand, child.args.clone())?;
        if death.actor.is_none() {
            let addr = read_address(&mut child.proc, &files.logs, RELISTEN_PATIENCE).await?;
            tracing::info!(child = %name, %addr, "listening again, from its checkpoint");
        }
        Ok(())
    }

    /// Restarts per child that was restarted (for `summary.json` and the progress line).
    pub(super) fn restarts(&self) -> BTreeMap<String, u32> {
        self.actors
            .iter()
            .chain(&self.discriminator)
            .filter(|s| s.restarts > 0)
            .map(|s| (s.proc.name.clone(), s.restarts))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A child that dies at every start is started again [`MAX_RESTARTS`] times, then the run
    /// is stopped with an error naming it; one that exits 0 is left alone.
    #[tokio::test]
    async fn a_child_that_keeps_dying_stops_the_run_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        // `sh actor --config …` exits 2 (no script `actor`): dies at every start.
        let files = RunFiles::with_exe("/bin/sh".into(), "run.toml".into(), dir.path().into());
        let proc = files.spawn("actor-0", "actor", vec![]).unwrap();
        let mut supervisor = Supervisor {
            actors: vec![Supervised::new(proc, "actor", vec![])],
            discriminator: None,
            first_backoff: Duration::from_millis(1),
        };
        let said = std::cell::RefCell::new(Vec::new());
        let err = loop {
            let death = supervisor.next_death().await;
            if let Err(e) = supervisor
                .restart(death, &files, |l| said.borrow_mut().push(l.to_owned()))
                .await
            {
                break e.to_string();
            }
        };
        assert_eq!(supervisor.restarts()["actor-0"], MAX_RESTARTS);
        assert_eq!(said.borrow().len() as u32, MAX_RESTARTS);
        assert!(
            said.borrow()[0].contains("actor-0 exited with exit status: 2"),
            "{:?}",
            said.borrow()
        );
        assert!(
            err.contains("actor-0 died 6 times") && err.contains("stopping the run"),
            "{err}"
        );

        let proc = RunFiles::with_exe("/bin/true".into(), "run.toml".into(), dir.path().into())
            .spawn("actor-1", "actor", vec![])
            .unwrap();
        let mut supervisor = Supervisor {
            actors: vec![Supervised::new(proc, "actor", vec![])],
            discriminator: None,
            first_backoff: Duration::from_millis(1),
        };
        let death = supervisor.next_death().await;
        supervisor
            .restart(death, &files, |_| panic!("not restarted"))
            .await
            .unwrap();
        assert!(supervisor.restarts().is_empty());
        // Nothing left to wait for: no further death comes.
        let none = tokio::time::timeout(Duration::from_millis(50), supervisor.next_death()).await;
        assert!(none.is_err());
    }
}

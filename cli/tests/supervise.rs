//! `pegmarl train` supervises its children (real processes): an actor and the discriminator
//! service killed with SIGKILL mid-run are started again — the actor under its id, the service
//! on the same address from its checkpoint — the run finishes its budget with every iteration
//! at the full batch, and summary.json counts the restarts.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

/// Longest wait for one expected launcher line: a failure bound, not a synchronisation.
const PATIENCE: Duration = Duration::from_secs(120);

const STEPS_PER_ITERATION: u64 = 4096;
const ITERATIONS: u64 = 24;

fn write_config(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("run.toml");
    std::fs::write(
        &path,
        format!(
            "scenario = \"lava-2\"\nmode = \"pegmarl\"\nseed = 5\n\
             total_env_steps = {}\ncheckpoint_every = 2\n\
             [actors]\ncount = 2\nenvs_per_actor = 8\n\
             [transport]\nprefix = \"sup{}\"\nrun_id = \"supervised\"\n\
             # The iteration an actor dies in waits for its restarted successor.\n\
             actor_timeout_ms = 60000\n",
            ITERATIONS * STEPS_PER_ITERATION,
            std::process::id()
        ),
    )
    .unwrap();
    path
}

/// The launcher's stderr lines, without colour codes, from a thread of their own.
fn lines_of(child: &mut Child) -> Receiver<String> {
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            let mut plain = String::new();
            let mut chars = line.chars();
            while let Some(c) = chars.next() {
                if c == '\u{1b}' {
                    chars.by_ref().find(|&c| c == 'm');
                } else {
                    plain.push(c);
                }
            }
            let _ = tx.send(plain);
        }
    });
    rx
}

/// Reads lines until one contains every needle; that line.
fn wait_for(lines: &Receiver<String>, needles: &[&str]) -> String {
    loop {
        let line = lines
            .recv_timeout(PATIENCE)
            .unwrap_or_else(|e| panic!("no launcher line with {needles:?}: {e}"));
        if needles.iter().all(|n| line.contains(n)) {
            return line;
        }
    }
}

/// The pid in a launcher's `started` line (`child=NAME pid=N`).
fn pid_in(line: &str) -> libc::pid_t {
    let at = line.find("pid=").expect("a pid field") + 4;
    line[at..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

fn kill9(pid: libc::pid_t) {
    // SAFETY: kill(2) with a pid the launcher reported for its own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
}

#[test]
fn a_killed_actor_and_a_killed_service_are_started_again_and_the_run_finishes_at_full_batch() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path());
    let run_dir = dir.path().join("run");
    let mut launcher = Command::new(env!("CARGO_BIN_EXE_pegmarl"))
        .args(["train", "--no-progress", "--config"])
        .arg(&config)
        .arg("--run-dir")
        .arg(&run_dir)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = lines_of(&mut launcher);
    let service = pid_in(&wait_for(&lines, &["started", "child=\"discriminator\""]));
    let actor = pid_in(&wait_for(&lines, &["started", "child=\"actor-1\""]));

    wait_for(&lines, &["iteration=3 "]);
    kill9(actor);
    wait_for(
        &lines,
        &["actor-1 exited with signal: 9", "restart 1 of at most"],
    );
    wait_for(&lines, &["started", "child=\"actor-1\""]);
    wait_for(&lines, &["iteration=8 "]);
    kill9(service);
    wait_for(
        &lines,
        &[
            "discriminator exited with signal: 9",
            "restart 1 of at most",
        ],
    );
    wait_for(&lines, &["listening again"]);

    let out = launcher.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "the launcher failed: {:?}",
        out.status
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        summary["restarts"],
        serde_json::json!({"actor-1": 1, "discriminator": 1}),
        "{summary}"
    );
    assert_eq!(
        summary["learner"]["env_steps"],
        ITERATIONS * STEPS_PER_ITERATION,
        "{summary}"
    );
    // Every iteration trained on the full batch (both chunks).
    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "env_steps").unwrap();
    let steps: Vec<u64> = rows
        .map(|r| r.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    let expected: Vec<u64> = (1..=ITERATIONS).map(|i| i * STEPS_PER_ITERATION).collect();
    assert_eq!(steps, expected, "one full batch per iteration");
}

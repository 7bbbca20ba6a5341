//! Fault tolerance of a run made of the real processes (DESIGN §4, §8; issue #5): the
//! discriminator service, the learner and actors are started by hand from the `pegmarl`
//! executable, as deploy/local/launch.sh does, each test under an iceoryx2 prefix of its own.
//!
//! Tests synchronise on what the processes show — the learner's metrics rows on stdout
//! (`--progress-json`), its final report, process exit — never on sleeps. Actors are frozen
//! with SIGSTOP where a test needs the learner to stand still (to inject chunks, to read the
//! resumed weights, to make a restarted actor the only source of chunks); the one fixed wait is
//! the window over which a waiting learner's or actor's CPU time is measured.

use pegmarl_core::checkpoint::Checkpoint;
use pegmarl_core::config::RunConfig;
use pegmarl_core::env::scenario_spec;
use pegmarl_learner::trainer::policy_section;
use pegmarl_transport::{
    CHUNK_LAYOUT_VERSION, CHUNK_MAGIC, ChunkDims, ChunkFlags, ChunkHeader, ChunkLayout,
    PolicySubscriber, TrajectoryPublisher, TransportNode, run_id_hash,
};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::Duration;

/// Generous bound for waits that end as soon as the awaited event happens; only a broken
/// system makes a test run into it.
const PATIENCE: Duration = Duration::from_secs(60);

/// PPO buffer per iteration; in 2 chunks of 4 envs, one chunk is 64 steps × 4 envs = 256.
const BUFFER_STEPS: u64 = 512;
const ENVS_PER_ACTOR: u64 = 4;
const CHUNK_STEPS: u64 = BUFFER_STEPS / 2;

/// Window over which the CPU time of a process that should be blocked is measured.
const CPU_WINDOW: Duration = Duration::from_millis(600);
/// Most CPU ticks (10 ms each) a blocked process may use in [`CPU_WINDOW`]; a process that
/// polls or spins uses most of the window (tens of ticks even on a shared, busy core).
const IDLE_TICKS: u64 = 12;

/// Per-test settings of [`write_config`].
struct Settings {
    mode: &'static str,
    iterations: u64,
    actor_timeout_ms: u64,
    checkpoint_every: u64,
    /// The `[actors]` section's lines after `envs_per_actor` (default: `count = 2`).
    actors: &'static str,
}

impl Settings {
    fn new(mode: &'static str, iterations: u64) -> Self {
        Settings {
            mode,
            iterations,
            actor_timeout_ms: 10_000,
            checkpoint_every: 10,
            actors: "count = 2",
        }
    }
}

/// A run configuration for one test: lava-2, 2 actors (unless `settings.actors` says
/// otherwise), small buffers, its own iceoryx2 prefix and run id.
fn write_config(dir: &Path, name: &str, settings: &Settings) -> PathBuf {
    let Settings {
        mode,
        iterations,
        actor_timeout_ms,
        checkpoint_every,
        actors,
    } = settings;
    let steps = iterations * BUFFER_STEPS;
    let path = dir.join(format!("{name}.toml"));
    let prefix = format!("f{}_{name}", std::process::id());
    std::fs::write(
        &path,
        format!(
            "scenario = \"lava-2\"\nmode = \"{mode}\"\nseed = 5\ntotal_env_steps = {steps}\n\
             checkpoint_every = {checkpoint_every}\n\
             [ppo]\nbuffer_steps = {BUFFER_STEPS}\n\
             [actors]\nenvs_per_actor = {ENVS_PER_ACTOR}\n{actors}\n\
             [transport]\nprefix = \"{prefix}\"\nrun_id = \"{name}\"\n\
             actor_timeout_ms = {actor_timeout_ms}\nlearner_queue_chunks = 2\n"
        ),
    )
    .unwrap();
    path
}

/// Releases the test's iceoryx2 prefix when dropped — after the test's processes (declared
/// later, so dropped and killed first), so the test leaves nothing in /dev/shm.
fn shared_memory_release(name: &str) -> pegmarl_transport::DomainRelease {
    pegmarl_transport::DomainRelease::new(&pegmarl_core::config::TransportConfig {
        prefix: format!("f{}_{name}", std::process::id()),
        ..pegmarl_core::config::TransportConfig::default()
    })
}

/// A child process that is killed when the test ends, however it ends.
struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
    lines: Option<Receiver<String>>,
    log_lines: Receiver<String>,
}

/// Sends every line of `from` into a channel (and, if given, appends it to `copy`), on a
/// thread of its own, so a test can wait for a line with a timeout.
fn line_reader(
    from: impl std::io::Read + Send + 'static,
    copy: Option<PathBuf>,
) -> Receiver<String> {
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        use std::io::Write;
        let mut file = copy.map(|p| std::fs::File::create(p).unwrap());
        for line in BufReader::new(from).lines() {
            let Ok(line) = line else { break };
            if let Some(f) = file.as_mut() {
                let _ = writeln!(f, "{line}");
            }
            // The receiver may be gone; the log copy goes on.
            let _ = tx.send(line);
        }
    });
    rx
}

impl Proc {
    fn spawn(dir: &Path, name: &str, args: &[&str]) -> Proc {
        let log = dir.join(format!("{name}.log"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_pegmarl"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            // Plain log lines, so tests can match messages.
            .env("NO_COLOR", "1")
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let lines = line_reader(child.stdout.take().unwrap(), None);
        let log_lines = line_reader(child.stderr.take().unwrap(), Some(log.clone()));
        Proc {
            name: name.to_owned(),
            child,
            log,
            lines: Some(lines),
            log_lines,
        }
    }

    /// Waits for a log line (stderr) containing `text`.
    fn wait_log(&self, text: &str) {
        let deadline = std::time::Instant::now() + PATIENCE;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.log_lines.recv_timeout(left) {
                Ok(line) if line.contains(text) => return,
                Ok(_) => {}
                Err(_) => panic!(
                    "{}: no log line with `{text}` within {PATIENCE:?}\n{}",
                    self.name,
                    self.log_tail()
                ),
            }
        }
    }

    fn pid(&self) -> libc::pid_t {
        self.child.id() as libc::pid_t
    }

    fn signal(&self, signal: libc::c_int) {
        // SAFETY: kill(2) on a child this test spawned and has not reaped yet.
        let rc = unsafe { libc::kill(self.pid(), signal) };
        assert_eq!(rc, 0, "signal {signal} to {}", self.name);
    }

    /// The end of the process's log, for failure messages.
    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        format!(
            "--- {} log ---\n{}",
            self.name,
            lines[lines.len().saturating_sub(15)..].join("\n")
        )
    }

    /// The next stdout line; panics (with the log) if none comes within [`PATIENCE`].
    fn next_line(&mut self, what: &str) -> Option<String> {
        let rx = self.lines.as_ref().expect("stdout reader");
        match rx.recv_timeout(PATIENCE) {
            Ok(line) => Some(line),
            Err(RecvTimeoutError::Disconnected) => None,
            Err(RecvTimeoutError::Timeout) => {
                panic!(
                    "{}: no {what} within {PATIENCE:?}\n{}",
                    self.name,
                    self.log_tail()
                )
            }
        }
    }

    /// Waits for the process to exit and checks that it succeeded.
    fn wait_success(&mut self) {
        let status = self.child.wait().unwrap();
        assert!(
            status.success(),
            "{} exited with {status}\n{}",
            self.name,
            self.log_tail()
        );
    }

    /// SIGINT, then the JSON report the process prints on stdout when it stops.
    fn stop_with_report(mut self) -> Value {
        self.signal(libc::SIGINT);
        let mut report = None;
        while let Some(line) = self.next_line("report") {
            if let Ok(v) = serde_json::from_str::<Value>(&line)
                && v.get("report").is_some()
            {
                report = Some(v);
            }
        }
        self.wait_success();
        report.unwrap_or_else(|| panic!("{} printed no report\n{}", self.name, self.log_tail()))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The learner's metrics rows as they come, and its final report.
struct LearnerRun {
    proc: Proc,
    rows: Vec<Value>,
    report: Option<Value>,
}

impl LearnerRun {
    fn start(dir: &Path, name: &str, config: &Path, run_dir: &Path, extra: &[&str]) -> LearnerRun {
        let (config, run_dir) = (config.to_str().unwrap(), run_dir.to_str().unwrap());
        let mut args = vec![
            "learner",
            "--config",
            config,
            "--run-dir",
            run_dir,
            "--progress-json",
            "--report-json",
        ];
        args.extend_from_slice(extra);
        LearnerRun {
            proc: Proc::spawn(dir, name, &args),
            rows: Vec::new(),
            report: None,
        }
    }

    /// Reads rows until one satisfies `pred`; returns it.
    fn row_where(&mut self, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        loop {
            let Some(line) = self.proc.next_line(what) else {
                panic!(
                    "learner stopped before {what}; rows: {:?}\n{}",
                    self.rows.iter().map(ids_of).collect::<Vec<_>>(),
                    self.proc.log_tail()
                );
            };
            let v: Value = serde_json::from_str(&line)
                .unwrap_or_else(|e| panic!("learner stdout line `{line}`: {e}"));
            if v.get("report").is_some() {
                self.report = Some(v);
                continue;
            }
            self.rows.push(v.clone());
            if pred(&v) {
                return v;
            }
        }
    }

    /// Stops the learner (SIGINT), reads the remaining rows until it exits successfully;
    /// returns its report.
    fn proc_stop_with_report(&mut self) -> Value {
        self.proc.signal(libc::SIGINT);
        self.finish()
    }

    /// Reads the remaining rows until the learner exits successfully; returns its report.
    fn finish(&mut self) -> Value {
        while let Some(line) = self.proc.next_line("final report") {
            let v: Value = serde_json::from_str(&line).unwrap();
            if v.get("report").is_some() {
                self.report = Some(v);
            } else {
                self.rows.push(v);
            }
        }
        self.proc.wait_success();
        self.report.clone().expect("the learner printed its report")
    }
}

/// Ids of the actors whose chunks a row trained on, an id once per chunk.
fn ids_of(row: &Value) -> Vec<u64> {
    row["actor_ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect()
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// The discriminator service with BFS demonstrations; returns it and its endpoint.
fn start_discriminator(dir: &Path, name: &str, config: &Path, ckpt_dir: &Path) -> (Proc, String) {
    let mut p = Proc::spawn(
        dir,
        name,
        &[
            "discriminator",
            "--config",
            config.to_str().unwrap(),
            "--bfs-demos",
            "lava-2",
            "--bind",
            "127.0.0.1:0",
            "--print-addr",
            "--checkpoint-dir",
            ckpt_dir.to_str().unwrap(),
        ],
    );
    let addr = p
        .next_line("bound address")
        .unwrap_or_else(|| panic!("discriminator exited\n{}", p.log_tail()));
    (p, format!("http://{}", addr.trim()))
}

fn start_actor(dir: &Path, name: &str, config: &Path, id: u32) -> Proc {
    Proc::spawn(
        dir,
        name,
        &[
            "actor",
            "--config",
            config.to_str().unwrap(),
            "--actor-id",
            &id.to_string(),
            "--report-json",
        ],
    )
}

/// CPU time (user + system, all threads, in clock ticks) a process has used so far.
fn cpu_ticks(pid: libc::pid_t) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..]
        .split_whitespace()
        .collect();
    fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap()
}

/// CPU ticks the processes use together over [`CPU_WINDOW`].
fn ticks_over_window(procs: &[&Proc]) -> u64 {
    let before: u64 = procs.iter().map(|p| cpu_ticks(p.pid())).sum();
    std::thread::sleep(CPU_WINDOW);
    procs.iter().map(|p| cpu_ticks(p.pid())).sum::<u64>() - before
}

/// Every chunk the learner received is accepted or rejected, every accepted one used or
/// counted as unused; every used one is in a row's batch; the env steps are the chunks' steps
/// (`chunk_steps` each).
fn check_accounting(report: &Value, rows: &[Value], chunk_steps: u64) {
    let unused: u64 = report["unused"].as_object().unwrap().values().map(u).sum();
    assert_eq!(
        u(&report["chunks_received"]),
        u(&report["chunks_accepted"]) + u(&report["chunks_rejected"]),
        "{report}"
    );
    assert_eq!(
        u(&report["chunks_accepted"]),
        u(&report["chunks_used"]) + unused,
        "{report}"
    );
    let by_reason: u64 = report["rejected_by_reason"]
        .as_object()
        .unwrap()
        .values()
        .map(u)
        .sum();
    assert_eq!(by_reason, u(&report["chunks_rejected"]), "{report}");
    let chunks: u64 = rows.iter().map(|r| ids_of(r).len() as u64).sum();
    assert_eq!(chunks, u(&report["chunks_used"]), "{report}");
    let mut steps = 0;
    for r in rows {
        steps += ids_of(r).len() as u64 * chunk_steps;
        assert_eq!(u(&r["env_steps"]), steps, "row {r}");
        assert_eq!(
            u(&r["batch_steps"]),
            ids_of(r).len() as u64 * chunk_steps,
            "row {r}"
        );
        assert_eq!(u(&r["chunks_accepted"]), ids_of(r).len() as u64, "row {r}");
    }
    assert_eq!(u(&report["env_steps"]), steps, "{report}");
    for a in report["per_actor"].as_array().unwrap() {
        assert_eq!(
            u(&a["sequence_gaps"]),
            0,
            "no chunk lost in transport: {report}"
        );
    }
}

fn per_actor(report: &Value, id: u64) -> Value {
    report["per_actor"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["actor_id"] == id)
        .cloned()
        .unwrap_or_else(|| panic!("no counters for actor {id}: {report}"))
}

#[test]
fn killed_actor_does_not_stop_training_and_a_restarted_actor_rejoins() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let settings = Settings {
        actor_timeout_ms: 1000,
        ..Settings::new("pegmarl", 160)
    };
    let budget = settings.iterations * BUFFER_STEPS;
    let config = write_config(d, "kill9", &settings);
    let _release = shared_memory_release("kill9");
    let run_dir = d.join("run");
    let (disc, endpoint) = start_discriminator(d, "discriminator", &config, &d.join("disc"));
    let mut learner = LearnerRun::start(
        d,
        "learner",
        &config,
        &run_dir,
        &["--discriminator", &endpoint],
    );
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let mut actor1 = start_actor(d, "actor-1", &config, 1);

    learner.row_where("a second iteration with both actors", |r| {
        u(&r["iteration"]) >= 2 && ids_of(r) == [0, 1]
    });
    // The survivor is frozen around the kill so the run cannot spend its budget before the
    // test looks again.
    actor0.signal(libc::SIGSTOP);
    actor1.child.kill().unwrap();
    actor1.child.wait().unwrap();
    actor0.signal(libc::SIGCONT);

    // Training goes on with the survivor at the full batch: one iteration waits out the
    // timeout and gives the dead actor's chunk to the survivor, the following ones ask both
    // chunks of it at once and do not wait for the dead one at all.
    let dropped = learner.row_where("an iteration without the killed actor", |r| {
        ids_of(r) == [0, 0]
    });
    assert_eq!(u(&dropped["actors_missing"]), 1, "{dropped}");
    for _ in 0..3 {
        learner.row_where("more iterations with the survivor", |r| ids_of(r) == [0, 0]);
    }

    // With the survivor frozen and the dead actor gone, the learner has nothing to do: it
    // must block, not spin.
    actor0.signal(libc::SIGSTOP);
    let ticks = ticks_over_window(&[&learner.proc]);
    assert!(
        ticks <= IDLE_TICKS,
        "the learner used {ticks} CPU ticks waiting for dead and frozen actors"
    );

    // A new process with the same id rejoins; while the survivor is frozen every iteration
    // can only come from it (the frozen survivor's chunks go to it after the timeout).
    let actor1b = start_actor(d, "actor-1-restarted", &config, 1);
    learner.row_where("an iteration from the restarted actor", |r| {
        ids_of(r) == [1, 1]
    });
    actor0.signal(libc::SIGCONT);
    learner.row_where("both actors again", |r| ids_of(r) == [0, 1]);
    let report = learner.finish();

    assert!(u(&report["env_steps"]) >= budget, "{report}");
    assert_eq!(
        u(&report["iterations"]),
        learner.rows.len() as u64,
        "{report}"
    );
    check_accounting(&report, &learner.rows, CHUNK_STEPS);
    let restarted = per_actor(&report, 1);
    assert_eq!(u(&restarted["restarts"]), 1, "{report}");
    // Each silent actor cost one wait for the timeout, not one per iteration it missed.
    let rows_missing = learner
        .rows
        .iter()
        .filter(|r| u(&r["actors_missing"]) > 0)
        .count() as u64;
    let timeouts = u(&report["timed_out_iterations"]);
    assert!(timeouts >= 2, "{report}");
    assert!(
        timeouts + 3 <= rows_missing,
        "{timeouts} iterations waited out the timeout of {rows_missing} with a missing actor"
    );

    let r0 = actor0.stop_with_report();
    let r1 = actor1b.stop_with_report();
    // Everything the survivor published reached the learner; the restarted actor's chunks
    // are counted under its id together with its killed predecessor's.
    assert_eq!(
        u(&per_actor(&report, 0)["received"]),
        u(&r0["chunks_published"]),
        "{report} {r0}"
    );
    assert!(u(&r1["chunks_published"]) >= 1, "{r1}");
    assert!(
        u(&restarted["received"]) > u(&r1["chunks_published"]),
        "{report} {r1}"
    );
    drop(disc);
}

/// Chunks per iteration of [`the_batch_stays_full_as_actors_join_and_leave_a_running_learner`]:
/// 512 steps as 4 chunks of 4 envs × 32 steps.
const ELASTIC_CHUNK_STEPS: u64 = BUFFER_STEPS / 4;

#[test]
fn the_batch_stays_full_as_actors_join_and_leave_a_running_learner() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let settings = Settings {
        // Long enough that only the killed actor times out, even on a busy machine.
        actor_timeout_ms: 3000,
        // One actor is launched; up to four may join; the batch is four chunks.
        actors: "count = 1\nmax = 4\nchunks_per_iteration = 4",
        ..Settings::new("mappo", 1_000_000)
    };
    let config = write_config(d, "elastic", &settings);
    let _release = shared_memory_release("elastic");
    let mut learner = LearnerRun::start(d, "learner", &config, &d.join("run"), &[]);
    let actor0 = start_actor(d, "actor-0", &config, 0);
    learner.row_where("iterations from the one actor", |r| {
        u(&r["iteration"]) >= 3 && ids_of(r) == [0, 0, 0, 0]
    });

    // Three more join the running learner, each with a chunk of the current weights, and
    // are asked for a chunk each from then on.
    let joined: Vec<Proc> = (1..4)
        .map(|id| start_actor(d, &format!("actor-{id}"), &config, id))
        .collect();
    learner.row_where("an iteration with all four", |r| ids_of(r) == [0, 1, 2, 3]);
    for _ in 0..3 {
        learner.row_where("more with all four", |r| ids_of(r) == [0, 1, 2, 3]);
    }

    // One stops on a signal and says so: its chunks go to the others at once.
    let [a1, mut a2, a3]: [Proc; 3] = joined.try_into().ok().unwrap();
    a3.stop_with_report();
    learner.row_where("iterations from the three that stay", |r| {
        ids_of(r) == [0, 0, 1, 2]
    });
    // One is killed: after one timeout its chunks go to the two that stay.
    a2.child.kill().unwrap();
    a2.child.wait().unwrap();
    learner.row_where("iterations from the two that stay", |r| {
        ids_of(r) == [0, 0, 1, 1]
    });
    for _ in 0..3 {
        learner.row_where("more from the two", |r| ids_of(r) == [0, 0, 1, 1]);
    }
    let report = learner.proc_stop_with_report();

    // Every iteration trained on the full batch, whoever collected it.
    for r in &learner.rows {
        assert_eq!(ids_of(r).len(), 4, "row {r}");
        assert_eq!(u(&r["batch_steps"]), BUFFER_STEPS, "row {r}");
    }
    check_accounting(&report, &learner.rows, ELASTIC_CHUNK_STEPS);
    // The kill re-split the chunks (the dead actor owed one); joins and the leave re-split
    // only when they came while a batch was still being collected.
    assert!(u(&report["resplits"]) >= 1, "{report}");
    // Only the killed actor was waited for; the one that said it leaves was not.
    assert_eq!(u(&report["timed_out_iterations"]), 1, "{report}");
    // The joiners' first chunks were collected with the current weights: the learner took
    // them (or, arriving after a full batch, counted them as surplus).
    for id in 1..4 {
        assert!(u(&per_actor(&report, id)["accepted"]) >= 1, "{report}");
    }
    let r0 = actor0.stop_with_report();
    let r1 = a1.stop_with_report();
    assert!(
        u(&r0["chunks_published"]) > u(&r1["chunks_published"]),
        "{r0} {r1}"
    );
}

/// A chunk as another implementation of the wire format would send it, through iceoryx2
/// directly: valid payload for `dims`, but a layout version from the future. Returns the
/// publisher, to be kept until the learner has taken the chunk: iceoryx2 drops queued samples
/// of a publisher that leaves before the subscriber connected to it (docs/TRANSPORT.md).
fn publish_wrong_layout_version(
    node: &TransportNode,
    run_id: &str,
    dims: ChunkDims,
) -> impl Sized + use<> {
    let layout = ChunkLayout::new(dims).unwrap();
    let payload = vec![0.0f32; layout.total_len()];
    let service = node
        .node()
        .service_builder(&node.names().trajectories.as_str().try_into().unwrap())
        .publish_subscribe::<[f32]>()
        .user_header::<ChunkHeader>()
        .open()
        .unwrap();
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(payload.len())
        .create()
        .unwrap();
    let mut sample = publisher
        .loan_slice_uninit(payload.len())
        .unwrap()
        .write_from_slice(&payload);
    *sample.user_header_mut() = ChunkHeader {
        magic: CHUNK_MAGIC,
        layout_version: CHUNK_LAYOUT_VERSION + 1,
        run_id_hash: run_id_hash(run_id),
        // Claims to be actor 0: a header this wrong is not attributed to anyone.
        actor_id: 0,
        flags: ChunkFlags::END_OF_SHARE.bits(),
        num_envs: dims.num_envs,
        steps_per_env: dims.steps_per_env,
        num_agents: dims.num_agents,
        global_state_dim: dims.global_state_dim,
        obs_dim: dims.obs_dim,
        personal_dim: dims.personal_dim,
        num_actions: dims.num_actions,
        payload_len: payload.len() as u64,
        ..ChunkHeader::default()
    };
    assert_eq!(sample.send().unwrap(), 1, "the learner is subscribed");
    (service, publisher)
}

#[test]
fn bad_chunks_injected_into_a_running_learner_are_rejected_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let iterations = 12;
    let config = write_config(d, "badchunk", &Settings::new("mappo", iterations));
    let _release = shared_memory_release("badchunk");
    let run = RunConfig::load(&config).unwrap();
    let mut learner = LearnerRun::start(d, "learner", &config, &d.join("run"), &[]);
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let actor1 = start_actor(d, "actor-1", &config, 1);
    learner.row_where("two iterations", |r| u(&r["iteration"]) >= 2);

    // Freeze the actors so the run cannot end before the bad chunks are in.
    actor0.signal(libc::SIGSTOP);
    actor1.signal(libc::SIGSTOP);
    let (_, dims) = chunk_dims();
    let node = TransportNode::create(&run.transport, run.actors.max_ids(), "injector").unwrap();
    let foreign = publish_wrong_layout_version(&node, &run.transport.run_id, dims);
    // Right wire format, wrong dims, from an id no actor of the run has.
    let wrong = ChunkDims {
        obs_dim: dims.obs_dim + 1,
        ..dims
    };
    let mut publisher = TrajectoryPublisher::create(&node, 2, wrong).unwrap();
    let payload = vec![0.0f32; ChunkLayout::new(wrong).unwrap().total_len()];
    publisher
        .publish(wrong.steps_per_env, &payload, 2, ChunkFlags::END_OF_SHARE)
        .unwrap();

    // Waiting for frozen actors (and past bad chunks) is blocking, not polling.
    let ticks = ticks_over_window(&[&learner.proc]);
    assert!(
        ticks <= IDLE_TICKS,
        "the learner used {ticks} CPU ticks waiting"
    );
    actor0.signal(libc::SIGCONT);
    actor1.signal(libc::SIGCONT);
    let report = learner.finish();
    drop((foreign, publisher, node));

    assert_eq!(u(&report["iterations"]), iterations, "{report}");
    assert_eq!(
        report["rejected_by_reason"],
        serde_json::json!({"wrong_layout_version": 1, "dims_mismatch": 1}),
        "{report}"
    );
    let rejected_in_rows: u64 = learner.rows.iter().map(|r| u(&r["chunks_rejected"])).sum();
    assert_eq!(rejected_in_rows, 2, "the rows count the rejections too");
    check_accounting(&report, &learner.rows, CHUNK_STEPS);
    assert_eq!(
        u(&report["chunks_used"]),
        2 * iterations,
        "every iteration had both chunks: {report}"
    );
    let published: u64 = [actor0, actor1]
        .into_iter()
        .map(|a| u(&a.stop_with_report()["chunks_published"]))
        .sum();
    assert_eq!(u(&report["chunks_received"]), published + 2, "{report}");
    assert_eq!(u(&report["chunks_accepted"]), published, "{report}");
}

/// lava-2's spec and the dims of one chunk in these tests' runs.
fn chunk_dims() -> (pegmarl_core::env::ScenarioSpec, ChunkDims) {
    let spec = scenario_spec("lava-2").unwrap();
    let dims = ChunkDims {
        num_envs: ENVS_PER_ACTOR as u32,
        steps_per_env: (CHUNK_STEPS / ENVS_PER_ACTOR) as u32,
        num_agents: spec.num_agents as u32,
        global_state_dim: spec.global_state_dim as u32,
        obs_dim: spec.obs_dim as u32,
        personal_dim: spec.personal_dim as u32,
        num_actions: spec.num_actions as u32,
    };
    (spec, dims)
}

/// The flat policy weights a learner checkpoint holds, in broadcast order.
fn checkpoint_policy(path: &Path, agents: usize) -> (Value, Vec<f32>) {
    let ckpt = Checkpoint::read(path).unwrap();
    let meta: Value = serde_json::from_str(&ckpt.meta).unwrap();
    let mut weights = Vec::new();
    for a in 0..agents {
        weights.extend_from_slice(&ckpt.section(&policy_section(a)).unwrap().data);
    }
    (meta, weights)
}

#[test]
fn resumed_run_continues_from_the_checkpoint_of_learner_and_discriminator() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let iterations = 24;
    let config = write_config(d, "resume", &Settings::new("pegmarl", iterations));
    let _release = shared_memory_release("resume");
    let run = RunConfig::load(&config).unwrap();
    let run_dir = d.join("run");
    let disc_dir = run_dir.join("checkpoints").join("discriminator");
    let (disc, endpoint) = start_discriminator(d, "discriminator", &config, &disc_dir);
    let mut first = LearnerRun::start(
        d,
        "learner",
        &config,
        &run_dir,
        &["--discriminator", &endpoint],
    );
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let actor1 = start_actor(d, "actor-1", &config, 1);
    first.row_where("three iterations", |r| u(&r["iteration"]) >= 3);
    // Frozen actors let the learner finish at most the iteration in flight before it stops.
    actor0.signal(libc::SIGSTOP);
    actor1.signal(libc::SIGSTOP);
    first.proc.signal(libc::SIGTERM);
    let stopped = first.finish();
    let k = u(&stopped["iterations"]);
    assert!(k >= 3 && k < iterations, "{stopped}");
    let last = first.rows.last().unwrap().clone();
    assert_eq!(u(&last["iteration"]), k);
    assert_eq!(u(&last["env_steps"]), u(&stopped["env_steps"]));

    let spec = scenario_spec("lava-2").unwrap();
    let (meta, saved) =
        checkpoint_policy(&run_dir.join("checkpoints/learner.ckpt"), spec.num_agents);
    assert_eq!(u(&meta["iteration"]), k, "{meta}");
    assert_eq!(meta["env_steps"], stopped["env_steps"], "{meta}");

    // Actors outlive the learner and wait for the next one without spinning.
    actor0.signal(libc::SIGCONT);
    actor1.signal(libc::SIGCONT);
    let ticks = ticks_over_window(&[&actor0, &actor1]);
    assert!(
        ticks <= IDLE_TICKS,
        "actors used {ticks} CPU ticks waiting for a learner"
    );
    // Frozen, so the resumed learner stays at its checkpoint's version until its weights
    // were read back.
    actor0.signal(libc::SIGSTOP);
    actor1.signal(libc::SIGSTOP);

    // The discriminator service restarts from the checkpoint it wrote on SIGTERM.
    let mut disc = disc;
    disc.signal(libc::SIGTERM);
    disc.wait_success();
    drop(disc);
    let (disc, endpoint) = start_discriminator(d, "discriminator-restarted", &config, &disc_dir);
    let mut second = LearnerRun::start(
        d,
        "learner-resumed",
        &config,
        &run_dir,
        &["--discriminator", &endpoint, "--resume"],
    );

    // The resumed learner publishes exactly the saved weights, as the saved version.
    let node = TransportNode::create(&run.transport, run.actors.max_ids(), "observer").unwrap();
    let mut observer = PolicySubscriber::create(&node, saved.len()).unwrap();
    let view = observer
        .wait_for_version(k, PATIENCE)
        .unwrap()
        .unwrap_or_else(|| {
            panic!(
                "no weights from the resumed learner\n{}",
                second.proc.log_tail()
            )
        });
    assert_eq!(view.version(), k);
    let bits = |w: &[f32]| w.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    assert!(
        bits(view.weights()) == bits(&saved),
        "resumed weights differ from the checkpoint's"
    );
    drop(observer);
    drop(node);

    actor0.signal(libc::SIGCONT);
    actor1.signal(libc::SIGCONT);
    let report = second.finish();
    assert_eq!(u(&report["iterations"]), iterations, "{report}");
    assert_eq!(
        u(&report["env_steps"]),
        iterations * BUFFER_STEPS,
        "{report}"
    );
    assert_eq!(u(&second.rows[0]["iteration"]), k + 1, "rows continue");

    // metrics.csv holds one run: iterations 1..=24 once each, env steps growing by a buffer.
    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len() as u64, iterations, "{csv}");
    for (i, row) in rows.iter().enumerate() {
        let i = i as u64 + 1;
        assert_eq!(row[col("iteration")], i.to_string(), "{csv}");
        assert_eq!(
            row[col("env_steps")],
            (i * BUFFER_STEPS).to_string(),
            "{csv}"
        );
    }
    // The restarted service went on from its checkpoint: one Update per iteration, no reset.
    let version = |i: u64| -> u64 {
        rows[i as usize - 1][col("disc_model_version")]
            .parse()
            .unwrap()
    };
    assert_eq!(version(k + 1), version(k) + 1, "{csv}");
    assert_eq!(version(k), version(k - 1) + 1, "{csv}");

    for a in [actor0, actor1] {
        a.stop_with_report();
    }
    drop(disc);
}

#[test]
fn learner_killed_between_checkpoints_resumes_from_the_last_one() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let iterations = 16;
    let settings = Settings {
        checkpoint_every: 3,
        ..Settings::new("mappo", iterations)
    };
    let config = write_config(d, "kill9learner", &settings);
    let _release = shared_memory_release("kill9learner");
    let run_dir = d.join("run");
    let mut first = LearnerRun::start(d, "learner", &config, &run_dir, &[]);
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let actor1 = start_actor(d, "actor-1", &config, 1);
    first.row_where("seven iterations", |r| u(&r["iteration"]) >= 7);
    // Frozen actors keep the learner from running far past the row the test saw.
    actor0.signal(libc::SIGSTOP);
    actor1.signal(libc::SIGSTOP);
    first.proc.child.kill().unwrap();
    first.proc.child.wait().unwrap();
    let ckpt = run_dir.join("checkpoints/learner.ckpt");
    let (meta, _) = checkpoint_policy(&ckpt, 2);
    let saved = u(&meta["iteration"]);
    assert!(
        (6..iterations).contains(&saved) && saved.is_multiple_of(3),
        "{meta}"
    );

    // The killed learner's ports are cleaned up by its successor (one learner per run).
    let mut second = LearnerRun::start(d, "learner-resumed", &config, &run_dir, &["--resume"]);
    actor0.signal(libc::SIGCONT);
    actor1.signal(libc::SIGCONT);
    let report = second.finish();
    assert_eq!(u(&report["iterations"]), iterations, "{report}");
    assert_eq!(u(&second.rows[0]["iteration"]), saved + 1, "rows continue");
    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    let iterations_in_csv: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(
        iterations_in_csv,
        (1..=iterations).collect::<Vec<_>>(),
        "rows after the checkpoint were dropped, not repeated: {csv}"
    );
    for a in [actor0, actor1] {
        a.stop_with_report();
    }
}

/// A loopback port that was free a moment ago, for a service that must come back on the same
/// address.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn start_discriminator_at(
    dir: &Path,
    name: &str,
    config: &Path,
    ckpt_dir: &Path,
    port: u16,
) -> Proc {
    let bind = format!("127.0.0.1:{port}");
    let mut p = Proc::spawn(
        dir,
        name,
        &[
            "discriminator",
            "--config",
            config.to_str().unwrap(),
            "--bfs-demos",
            "lava-2",
            "--bind",
            &bind,
            "--print-addr",
            "--checkpoint-dir",
            ckpt_dir.to_str().unwrap(),
        ],
    );
    let addr = p
        .next_line("bound address")
        .unwrap_or_else(|| panic!("discriminator exited\n{}", p.log_tail()));
    assert_eq!(addr.trim(), bind);
    p
}

#[test]
fn discriminator_killed_during_a_run_restarts_from_the_learners_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let iterations = 20;
    // The learner checkpoints every iteration, and asks the service to checkpoint with it.
    let settings = Settings {
        checkpoint_every: 1,
        ..Settings::new("pegmarl", iterations)
    };
    let config = write_config(d, "discrestart", &settings);
    let _release = shared_memory_release("discrestart");
    let ckpt_dir = d.join("disc");
    let port = free_port();
    let endpoint = format!("http://127.0.0.1:{port}");
    let disc = start_discriminator_at(d, "discriminator", &config, &ckpt_dir, port);
    let mut learner = LearnerRun::start(
        d,
        "learner",
        &config,
        &d.join("run"),
        &["--discriminator", &endpoint],
    );
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let actor1 = start_actor(d, "actor-1", &config, 1);
    learner.row_where("two iterations", |r| u(&r["iteration"]) >= 2);

    // Kill the service (no checkpoint of its own on the way down) while the actors are
    // frozen, then let the learner run into the gap.
    actor0.signal(libc::SIGSTOP);
    actor1.signal(libc::SIGSTOP);
    let mut disc = disc;
    disc.child.kill().unwrap();
    disc.child.wait().unwrap();
    drop(disc);
    actor0.signal(libc::SIGCONT);
    actor1.signal(libc::SIGCONT);
    learner.proc.wait_log("discriminator service unreachable");
    let disc = start_discriminator_at(d, "discriminator-restarted", &config, &ckpt_dir, port);
    disc.wait_log("restored discriminators from checkpoint");

    let report = learner.finish();
    assert_eq!(u(&report["iterations"]), iterations, "{report}");
    assert!(u(&report["discriminator_retries"]) >= 1, "{report}");
    check_accounting(&report, &learner.rows, CHUNK_STEPS);
    // One Update per iteration and no reset: the restored service went on from the checkpoint
    // it wrote with the learner's last one. Killed between an Update and the next checkpoint,
    // it lost that one Update (checkpoint_every = 1), never more.
    let versions: Vec<u64> = learner
        .rows
        .iter()
        .map(|r| u(&r["disc_model_version"]))
        .collect();
    assert!(
        versions.windows(2).all(|w| w[1] >= w[0]),
        "model versions must not go back: {versions:?}"
    );
    assert!(
        *versions.last().unwrap() >= iterations - 1,
        "at most one Update lost: {versions:?}"
    );
    for a in [actor0, actor1] {
        a.stop_with_report();
    }
    drop(disc);
}

#[test]
fn an_actor_id_outside_the_configured_range_is_refused_at_start() {
    // A replacement actor reuses the id of the one it replaces; a fresh id beyond
    // actors.count would have no slot in the learner's iteration.
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "badid", &Settings::new("mappo", 1));
    let _release = shared_memory_release("badid");
    let out = Command::new(env!("CARGO_BIN_EXE_pegmarl"))
        .args(["actor", "--config"])
        .arg(&config)
        .args(["--actor-id", "2"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("actor id 2 is out of range: ids are 0..actors.max = 2"),
        "{stderr}"
    );
}

#[test]
fn an_actor_with_the_wrong_ingest_token_is_refused_and_exits_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let right = write_config(d, "token", &Settings::new("mappo", 1));
    let _release = shared_memory_release("token");
    let text = std::fs::read_to_string(&right).unwrap();
    std::fs::write(&right, format!("{text}grpc_token = \"right-token\"\n")).unwrap();
    let wrong = d.join("wrong.toml");
    std::fs::write(&wrong, format!("{text}grpc_token = \"wrong-token\"\n")).unwrap();

    let addr_file = d.join("grpc.addr");
    let mut learner = LearnerRun::start(
        d,
        "learner",
        &right,
        &d.join("run"),
        &[
            "--grpc-bind",
            "127.0.0.1:0",
            "--grpc-addr-file",
            addr_file.to_str().unwrap(),
        ],
    );
    let addr = learner.row_where("the grpc address", |v| v.get("grpc_addr").is_some());
    let url = format!("http://{}", addr["grpc_addr"].as_str().unwrap());
    // The file a script reads holds the same bound address (port 0 made a real one).
    let written = std::fs::read_to_string(&addr_file).unwrap();
    assert_eq!(
        written,
        format!("{}\n", addr["grpc_addr"].as_str().unwrap())
    );
    assert!(!written.ends_with(":0\n"), "{written}");
    let mut actor = Command::new(env!("CARGO_BIN_EXE_pegmarl"))
        .args(["actor", "--config"])
        .arg(&wrong)
        .args(["--actor-id", "1", "--learner-grpc", &url])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The refusal ends the actor at once: its stderr reaches end of file when it exits. The
    // bound only turns a hang into a failure.
    let mut pipe = actor.stderr.take().unwrap();
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        let mut text = String::new();
        let _ = std::io::Read::read_to_string(&mut pipe, &mut text);
        let _ = tx.send(text);
    });
    let Ok(stderr) = rx.recv_timeout(Duration::from_secs(60)) else {
        let _ = actor.kill();
        panic!("the actor with the wrong token kept running");
    };
    let status = actor.wait().unwrap();
    assert!(!status.success(), "{stderr}");
    assert!(
        stderr.contains("the learner refused the actor") && stderr.contains("transport.grpc_token"),
        "{stderr}"
    );
}

/// `--grpc-addr-file` without an ingest to hold the address of is refused before the learner
/// touches its run directory.
#[test]
fn a_grpc_address_file_without_a_grpc_ingest_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = write_config(d, "noingest", &Settings::new("mappo", 1));
    let run_dir = d.join("run");
    let addr_file = d.join("learner.addr");
    let (status, stderr) = run_to_end(&[
        "learner",
        "--config",
        config.to_str().unwrap(),
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--grpc-addr-file",
        addr_file.to_str().unwrap(),
    ]);
    assert!(!status.success(), "{stderr}");
    assert!(
        stderr.contains("learner.addr")
            && stderr.contains("no gRPC ingest is served (set --grpc-bind"),
        "{stderr}"
    );
    assert!(!run_dir.exists() && !addr_file.exists());
}

/// Runs `pegmarl ARGS` to completion; its exit status and stderr.
fn run_to_end(args: &[&str]) -> (std::process::ExitStatus, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pegmarl"))
        .args(args)
        .env("NO_COLOR", "1")
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A live run directory is locked: while a learner runs on it, `pegmarl train --resume` and a
/// second `pegmarl learner --resume` on the same directory are refused at once, naming the
/// holder, and the live run's metrics, config and checkpoints are untouched.
#[test]
fn a_second_learner_or_launcher_on_a_live_run_directory_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = write_config(d, "lock", &Settings::new("mappo", 8));
    let _release = shared_memory_release("lock");
    let run_dir = d.join("run");
    let mut learner = LearnerRun::start(d, "learner", &config, &run_dir, &[]);
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let actor1 = start_actor(d, "actor-1", &config, 1);
    learner.row_where("two iterations", |r| u(&r["iteration"]) >= 2);
    // Frozen actors: the learner waits, holding the directory, and writes nothing meanwhile.
    actor0.signal(libc::SIGSTOP);
    actor1.signal(libc::SIGSTOP);
    let snapshot = |name: &str| std::fs::read(run_dir.join(name)).ok();
    let before = (
        snapshot("metrics.csv"),
        snapshot("config.toml"),
        snapshot("checkpoints/learner.ckpt"),
    );
    let (config, run) = (config.to_str().unwrap(), run_dir.to_str().unwrap());
    let holder = format!("pid {}", learner.proc.pid());
    for args in [
        vec![
            "train",
            "--config",
            config,
            "--run-dir",
            run,
            "--resume",
            "--no-progress",
        ],
        vec!["learner", "--config", config, "--run-dir", run, "--resume"],
    ] {
        let (status, stderr) = run_to_end(&args);
        assert!(!status.success(), "{args:?} ran");
        assert!(
            stderr.contains("is in use by")
                && stderr.contains(&holder)
                && stderr.contains("learner"),
            "{args:?}: {stderr}"
        );
    }
    // The live learner may still finish the iteration whose chunks arrived before the stop:
    // its metrics may grow, never shrink; its config and checkpoint are its own.
    let (metrics, config_toml, ckpt) = before;
    let metrics_after = snapshot("metrics.csv").unwrap();
    assert!(
        metrics_after.starts_with(&metrics.unwrap()),
        "the live run's metrics.csv was rewritten"
    );
    assert_eq!(
        snapshot("config.toml"),
        config_toml,
        "config.toml was rewritten"
    );
    assert_eq!(
        snapshot("checkpoints/learner.ckpt"),
        ckpt,
        "a checkpoint was written"
    );
    actor0.signal(libc::SIGCONT);
    actor1.signal(libc::SIGCONT);
    let report = learner.finish();
    assert_eq!(u(&report["iterations"]), 8, "{report}");
    // The run ended and its lock is free; a learner resuming it by hand with another config
    // (here another seed) is refused, naming the field, and changes nothing.
    assert!(run_dir.join("run.lock").exists());
    let other = d.join("other.toml");
    let text = std::fs::read_to_string(config).unwrap();
    assert!(text.contains("seed = 5\n"), "{text}");
    std::fs::write(&other, text.replace("seed = 5\n", "seed = 6\n")).unwrap();
    let own = snapshot("config.toml");
    let (status, stderr) = run_to_end(&[
        "learner",
        "--config",
        other.to_str().unwrap(),
        "--run-dir",
        run,
        "--resume",
    ]);
    assert!(!status.success());
    assert!(
        stderr.contains("cannot resume the run")
            && stderr.contains("`seed` would change from 5 to 6"),
        "{stderr}"
    );
    assert_eq!(snapshot("config.toml"), own);
}

/// A second actor started with a live actor's id is refused at once, naming the id and the
/// holder; the first keeps its id (no restart counted) and the run finishes with both chunks in
/// every iteration.
#[test]
fn a_duplicate_actor_id_is_refused_while_the_first_runs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let iterations = 6;
    let config = write_config(d, "dupid", &Settings::new("mappo", iterations));
    let _release = shared_memory_release("dupid");
    let mut learner = LearnerRun::start(d, "learner", &config, &d.join("run"), &[]);
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let actor1 = start_actor(d, "actor-1", &config, 1);
    learner.row_where("one iteration", |r| u(&r["iteration"]) >= 1);
    let (status, stderr) = run_to_end(&[
        "actor",
        "--config",
        config.to_str().unwrap(),
        "--actor-id",
        "0",
    ]);
    assert!(!status.success(), "the duplicate ran");
    assert!(
        stderr.contains("actor id 0 of run")
            && stderr.contains("is taken by a live actor")
            && stderr.contains(&format!("pid {}", actor0.pid())),
        "{stderr}"
    );
    let report = learner.finish();
    assert_eq!(u(&report["iterations"]), iterations, "{report}");
    assert_eq!(u(&per_actor(&report, 0)["restarts"]), 0, "{report}");
    assert_eq!(u(&report["chunks_used"]), 2 * iterations, "{report}");
    drop((actor0, actor1));
}

/// An actor started with another scenario's config (same run id and prefix) gets weights that
/// never fit its networks: after a bounded number of rejections it stops with an error naming
/// its own scenario and parameter count and the learner's, instead of retrying forever.
#[test]
fn an_actor_whose_weights_never_fit_stops_naming_both_configs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = write_config(d, "nofit", &Settings::new("mappo", 4));
    let _release = shared_memory_release("nofit");
    let _learner = LearnerRun::start(d, "learner", &config, &d.join("run"), &[]);
    let other = d.join("lava-4.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(
        &other,
        text.replace("scenario = \"lava-2\"", "scenario = \"lava-4\""),
    )
    .unwrap();
    let mut actor = start_actor(d, "actor-0", &other, 0);
    let status = actor.child.wait().unwrap();
    assert!(!status.success(), "the mismatched actor exited 0");
    let log = std::fs::read_to_string(&actor.log).unwrap_or_default();
    // Let the reader thread finish copying the log.
    while actor.log_lines.recv_timeout(PATIENCE).is_ok() {}
    let log = std::fs::read_to_string(&actor.log).unwrap_or(log);
    assert!(
        log.contains("the learner's weights do not fit this actor")
            && log.contains("scenario `lava-4`")
            && log.contains("policy parameter count mismatch"),
        "{log}"
    );
}

/// The outside client's first finding, run again against a live learner: a chunk from a live
/// actor id at the current policy version whose every reward is 3.0e38 (finite, so it passes
/// the finiteness check) is rejected as `out_of_bounds`; the run trains on to its budget with
/// finite losses, its checkpoint is finite, and a learner resumes from it.
#[test]
fn a_chunk_of_huge_finite_rewards_is_rejected_and_the_run_stays_finite_and_resumable() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let iterations = 6;
    let config = write_config(d, "huge", &Settings::new("mappo", iterations));
    let _release = shared_memory_release("huge");
    let run = RunConfig::load(&config).unwrap();
    let run_dir = d.join("run");
    let mut learner = LearnerRun::start(d, "learner", &config, &run_dir, &[]);
    let actor0 = start_actor(d, "actor-0", &config, 0);
    let actor1 = start_actor(d, "actor-1", &config, 1);
    learner.row_where("two iterations", |r| u(&r["iteration"]) >= 2);
    actor0.signal(libc::SIGSTOP);
    actor1.signal(libc::SIGSTOP);
    // Once the learner waits (idle), the weights it last published are the version it takes.
    assert!(ticks_over_window(&[&learner.proc]) <= IDLE_TICKS);
    let (spec, dims) = chunk_dims();
    let node = TransportNode::create(&run.transport, run.actors.max_ids(), "injector").unwrap();
    let num_params = spec.num_agents
        * run
            .ppo
            .policy_spec(spec.obs_dim, spec.num_actions)
            .num_params();
    let mut weights = PolicySubscriber::create(&node, num_params).unwrap();
    let mut version = weights
        .wait_for_version(0, PATIENCE)
        .unwrap()
        .expect("the learner's weights")
        .version();
    let layout = ChunkLayout::new(dims).unwrap();
    let mut payload = vec![0.0f32; layout.total_len()];
    {
        let s = layout.sections_mut(&mut payload).unwrap();
        s.avail_actions.fill(1.0);
        s.rewards.fill(3.0e38);
    }
    let mut forger = TrajectoryPublisher::create(&node, 0, dims).unwrap();
    // Shares queued before the freeze can let the learner finish an iteration after the
    // version was read; a chunk of the old version is then refused as stale before its values
    // are looked at. Forged again at the newest version until the learner judges its values.
    let mut stale = 0;
    loop {
        forger
            .publish(
                dims.steps_per_env,
                &payload,
                version,
                ChunkFlags::END_OF_SHARE,
            )
            .unwrap();
        let line = loop {
            let line = learner
                .proc
                .log_lines
                .recv_timeout(PATIENCE)
                .expect("a rejection line");
            if line.contains("rejected trajectory chunk") {
                break line;
            }
        };
        if !line.contains("stale_policy") || stale == 5 {
            assert!(line.contains("out_of_bounds"), "{line}");
            break;
        }
        stale += 1;
        version = weights.latest().unwrap().map_or(version, |w| w.version());
    }
    actor0.signal(libc::SIGCONT);
    actor1.signal(libc::SIGCONT);
    let report = learner.finish();
    drop((forger, weights, node));

    assert_eq!(u(&report["iterations"]), iterations, "{report}");
    let expected = if stale == 0 {
        serde_json::json!({"out_of_bounds": 1})
    } else {
        serde_json::json!({"out_of_bounds": 1, "stale_policy": stale})
    };
    assert_eq!(report["rejected_by_reason"], expected, "{report}");
    for row in &learner.rows {
        for column in ["value_loss", "policy_loss", "entropy"] {
            let v = row[column].as_f64().unwrap_or(f64::NAN);
            assert!(v.is_finite(), "{column} = {v} in {row}");
        }
    }
    let (_, trained) = checkpoint_policy(&run_dir.join("checkpoints/learner.ckpt"), 2);
    assert!(trained.iter().all(|w| w.is_finite()));
    // Resumable: a learner started again on the run loads the checkpoint (its budget is spent,
    // so it ends at once with the same counts).
    let mut resumed = LearnerRun::start(d, "learner-2", &config, &run_dir, &["--resume"]);
    let again = resumed.finish();
    assert_eq!(u(&again["iterations"]), iterations, "{again}");
    for actor in [actor0, actor1] {
        actor.stop_with_report();
    }
}

/// Messages in flight at once in the memory probe below.
const CONCURRENT_MESSAGES: usize = 32;

/// The outside client's memory finding, run again against a live learner: a lava-2 run with one
/// actor and 16,384-step iterations (one 2.9 MB chunk per iteration) trains two iterations,
/// its actor is frozen, and 32 `PushChunks` streams on connections of their own, released
/// together, each send one message the size of the run's largest chunk (the most the sized
/// message limit lets through). At most `actors.count + 4` connections are held and
/// `actors.count + 1` streams admitted at once; the other connections are closed as they are
/// accepted and the other streams refused before any of their messages is read, so the learner's peak RSS stays
/// within twice its peak while training (measured: 38 → 49 MiB; with the cap lifted, 38 →
/// 115–119 MiB). Every stream is forwarded (its chunk then rejected
/// by validation: its header is zeros), refused, or finds its connection closed, and the
/// learner's report counts each.
#[test]
fn concurrent_chunk_sized_messages_leave_the_learners_peak_memory_within_twice_its_baseline() {
    use pegmarl_proto::learner::v1 as pb;
    use pegmarl_proto::tonic;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = d.join("memory.toml");
    std::fs::write(
        &config,
        format!(
            "scenario = \"lava-2\"\nmode = \"mappo\"\nseed = 5\ntotal_env_steps = 327680\n\
             [ppo]\nbuffer_steps = 16384\n[actors]\ncount = 1\nenvs_per_actor = 16\n\
             [transport]\nprefix = \"f{}_memory\"\nrun_id = \"memory\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let _release = shared_memory_release("memory");
    let run = RunConfig::load(&config).unwrap();
    let spec = scenario_spec("lava-2").unwrap();
    let layout =
        ChunkLayout::new(pegmarl_transport::rollout_chunk::chunk_dims(&spec, &run)).unwrap();
    let run_dir = d.join("run");
    let mut learner = LearnerRun::start(
        d,
        "learner",
        &config,
        &run_dir,
        &["--grpc-bind", "127.0.0.1:0"],
    );
    let addr = learner.row_where("the grpc address", |v| v.get("grpc_addr").is_some());
    let url = format!("http://{}", addr["grpc_addr"].as_str().unwrap());
    let token = std::fs::read_to_string(run_dir.join("grpc.token")).unwrap();
    let actor = start_actor(d, "actor-0", &config, 0);
    learner.row_where("two iterations", |r| u(&r["iteration"]) >= 2);
    actor.signal(libc::SIGSTOP);
    let pid = learner.proc.child.id();
    let baseline = pegmarl_core::process::peak_rss_mib(pid).unwrap();

    let payload = vec![0u8; layout.total_len() * 4];
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let outcomes: Vec<Result<u64, tonic::Status>> = runtime.block_on(async {
        let start = std::sync::Arc::new(tokio::sync::Barrier::new(CONCURRENT_MESSAGES));
        let mut tasks = Vec::new();
        for _ in 0..CONCURRENT_MESSAGES {
            // Lazy: a connection beyond the cap fails the call, not the set-up.
            let channel = tonic::transport::Endpoint::from_shared(url.clone())
                .unwrap()
                .connect_lazy();
            let mut client = pb::trajectory_ingest_client::TrajectoryIngestClient::new(channel);
            let message = pb::TrajectoryChunk {
                header: vec![0u8; pegmarl_transport::CHUNK_HEADER_BYTES].into(),
                payload: payload.clone().into(),
            };
            let mut request = tonic::Request::new(tokio_stream::iter(vec![message]));
            request.metadata_mut().insert(
                "authorization",
                format!("Bearer {}", token.trim()).parse().unwrap(),
            );
            let start = start.clone();
            tasks.push(tokio::spawn(async move {
                start.wait().await;
                client
                    .push_chunks(request)
                    .await
                    .map(|r| r.into_inner().chunks_forwarded)
            }));
        }
        let mut outcomes = Vec::new();
        for task in tasks {
            outcomes.push(task.await.unwrap());
        }
        outcomes
    });
    let peak = pegmarl_core::process::peak_rss_mib(pid).unwrap();
    // Streams the server admitted forwarded their one message; the others were refused
    // (RESOURCE_EXHAUSTED) or found their connection closed (the client sees a cancelled call
    // or a broken pipe, depending on how far it got).
    let forwarded = outcomes.iter().filter(|o| matches!(o, Ok(1))).count();
    let refused = outcomes
        .iter()
        .filter(|o| matches!(o, Err(s) if s.code() == tonic::Code::ResourceExhausted))
        .count();
    assert!(
        outcomes.iter().all(|o| matches!(o, Ok(1) | Err(_))),
        "{outcomes:?}"
    );
    eprintln!(
        "learner peak RSS {baseline:.1} MiB before, {peak:.1} MiB after {CONCURRENT_MESSAGES} \
         messages of {} bytes ({forwarded} forwarded, {refused} streams refused, the rest \
         on connections closed at accept)",
        payload.len()
    );
    assert!(
        peak <= 2.0 * baseline,
        "peak RSS {peak:.1} MiB after the probe, {baseline:.1} MiB before"
    );

    actor.signal(libc::SIGCONT);
    let report = learner.proc.stop_with_report();
    actor.stop_with_report();
    let ingest = &report["grpc_ingest"];
    assert_eq!(
        u(&ingest["streams"]) + u(&ingest["refused_connections"]),
        CONCURRENT_MESSAGES as u64,
        "every connection was accepted with its stream or closed at accept: {report}"
    );
    assert!(u(&ingest["refused_connections"]) > 0, "{report}");
    assert_eq!(u(&ingest["forwarded"]), forwarded as u64, "{report}");
    assert_eq!(
        u(&ingest["over_capacity_streams"]) + u(&ingest["forwarded"]),
        u(&ingest["streams"]),
        "{report}"
    );
    assert_eq!(u(&report["chunks_rejected"]), forwarded as u64, "{report}");
}

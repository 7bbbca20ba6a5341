//! `pegmarl train` end to end: the real executable launches the discriminator service, the
//! learner and two actors as processes (unique iceoryx2 prefix), trains a short lava-2 pegmarl
//! run and leaves a complete run directory.

mod common;

use common::{failed, train};
use std::path::Path;
use std::process::Command;

const REQUIRED_COLUMNS: [&str; 6] = [
    "iteration",
    "env_steps",
    "wall_s",
    "mean_return",
    "success_rate",
    "env_steps_per_s",
];

fn write_config(dir: &Path, name: &str, mode: &str, steps: u64) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let prefix = format!("t{}_{name}", std::process::id());
    std::fs::write(
        &path,
        format!(
            "scenario = \"lava-2\"\nmode = \"{mode}\"\nseed = 3\ntotal_env_steps = {steps}\n\
             [actors]\ncount = 2\nenvs_per_actor = 8\n\
             [transport]\nprefix = \"{prefix}\"\nrun_id = \"{name}\"\n"
        ),
    )
    .unwrap();
    path
}

/// Every actor exited on the learner's final weights (the end-of-run notice), not on the
/// launcher's signal.
fn assert_every_actor_saw_the_end(summary: &serde_json::Value) {
    for actor in summary["actors"].as_array().unwrap() {
        assert_eq!(actor["run_finished"], true, "{summary}");
        // The link's counters: a healthy run loses no send and rejects no weights.
        assert_eq!(actor["not_delivered"], 0, "{summary}");
        assert_eq!(actor["timed_out"], 0, "{summary}");
        assert_eq!(actor["weights_rejected"], 0, "{summary}");
        let got = actor["weights_received"].as_u64().unwrap();
        assert!(
            got >= actor["chunks_published"].as_u64().unwrap(),
            "{summary}"
        );
    }
}

/// Every one of `iterations` iterations had both actors' shares, nothing was rejected, and
/// actor 1's shares came over gRPC; both actors exited on the end-of-run notice.
fn assert_both_routes(summary: &serde_json::Value, iterations: u64) {
    assert_every_actor_saw_the_end(summary);
    let learner = &summary["learner"];
    assert_eq!(learner["iterations"], iterations, "{summary}");
    assert_eq!(learner["chunks_rejected"], 0, "{summary}");
    assert_eq!(
        learner["accepted_per_actor"],
        serde_json::json!([[0, iterations], [1, iterations]]),
        "both shares in every iteration: {summary}"
    );
    assert_eq!(
        learner["chunks_remote"], iterations,
        "actor 1 came over gRPC: {summary}"
    );
}

#[test]
fn short_pegmarl_run_with_two_actors_loses_no_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "pegmarl2", "pegmarl", 4 * 4096);
    let run_dir = dir.path().join("run");
    let summary = train(&config, &run_dir, &["--set", "discriminator.eta=0.03"]);
    let learner = &summary["learner"];
    assert_eq!(learner["iterations"], 4, "{summary}");
    // The override reached the resolved config every process read.
    let resolved = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    assert!(resolved.contains("eta = 0.03"), "{resolved}");
    assert_eq!(learner["env_steps"], 4 * 4096, "{summary}");
    assert_eq!(learner["chunks_rejected"], 0, "{summary}");
    let actors = summary["actors"].as_array().unwrap();
    assert_eq!(actors.len(), 2, "{summary}");
    let published: u64 = actors
        .iter()
        .map(|a| a["chunks_published"].as_u64().unwrap())
        .sum();
    assert_eq!(
        learner["chunks_received"].as_u64().unwrap(),
        published,
        "every published chunk was received: {summary}"
    );
    assert_eq!(published, 8, "{summary}");
    assert_every_actor_saw_the_end(&summary);

    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for column in REQUIRED_COLUMNS.iter().chain(&[
        "policy_loss",
        "entropy",
        "approx_kl",
        "clip_fraction",
        "explained_variance",
        "disc_behavior_loss",
        "disc_transition_loss",
        "d_behavior_mean",
        "d_transition_mean",
    ]) {
        assert!(
            header.contains(column),
            "metrics.csv lacks `{column}`: {header:?}"
        );
    }
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4);
    // Per agent of lava-2, the fraction of rows with D̄ < 0.5; no agents 2 and 3.
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for row in &rows {
        for agent in 0..2 {
            let f: f64 = row[col(&format!("d_transition_below_half_agent{agent}"))]
                .parse()
                .unwrap();
            assert!((0.0..=1.0).contains(&f), "agent {agent}: {f}");
        }
        assert_eq!(row[col("d_transition_below_half_agent2")], "");
        assert_eq!(row[col("d_transition_below_half_agent3")], "");
    }
    for file in [
        "config.toml",
        "checkpoints/learner.ckpt",
        "checkpoints/discriminator/discriminator.ckpt",
        "learning_curve.png",
    ] {
        assert!(run_dir.join(file).is_file(), "run directory lacks {file}");
    }
    assert_tensorboard_images(&run_dir);
}

/// The run's tb/ holds its learning-curve PNG as the image `curves/mean_return`, byte for byte.
fn assert_tensorboard_images(run_dir: &Path) {
    use pegmarl_learner::tensorboard::{EventPayload, read_events};
    let png = std::fs::read(run_dir.join("learning_curve.png")).unwrap();
    let images: Vec<_> = std::fs::read_dir(run_dir.join("tb"))
        .unwrap()
        .flat_map(|f| read_events(&f.unwrap().path()).unwrap())
        .filter_map(|e| match e.payload {
            Some(EventPayload::Summary(s)) => Some(s.value),
            _ => None,
        })
        .flatten()
        .filter_map(|v| Some((v.tag, v.image?)))
        .collect();
    let curve = images
        .iter()
        .find(|(tag, _)| tag == "curves/mean_return")
        .expect("the learning curve is a TensorBoard image");
    assert_eq!(curve.1.encoded_image_string, png);
}

#[test]
fn a_bad_override_fails_at_start_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (set, needle) in [
        ("discriminator.etaa=0.1", "etaa"),
        // The value came from the flag: the message says so instead of naming no file.
        (
            "discriminator.eta=-1",
            "invalid config (from the command line): field `discriminator.eta`",
        ),
    ] {
        let run_dir = dir.path().join("run");
        let stderr = failed(common::pegmarl([
            "train".as_ref(),
            "--scenario".as_ref(),
            "lava-2".as_ref(),
            "--set".as_ref(),
            set.as_ref(),
            "--run-dir".as_ref(),
            run_dir.as_os_str(),
            "--no-progress".as_ref(),
        ]));
        assert!(stderr.contains(needle), "{set}: {stderr}");
    }
    assert!(!dir.path().join("run").exists(), "nothing was started");
}

#[test]
fn demonstrations_of_other_dimensions_fail_at_start_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    // lava-3 demonstrations (3 agents) for a lava-2 learner.
    let demos = dir.path().join("demos");
    let status = Command::new(env!("CARGO_BIN_EXE_pegmarl"))
        .args([
            "demos",
            "collect",
            "--scenario",
            "lava-3",
            "--source",
            "bfs",
            "--episodes",
            "5",
            "--out",
        ])
        .arg(&demos)
        .status()
        .unwrap();
    assert!(status.success());
    let config = write_config(dir.path(), "mismatch", "pegmarl", 4096);
    let stderr = failed(
        Command::new(env!("CARGO_BIN_EXE_pegmarl"))
            .args(["train", "--config"])
            .arg(&config)
            .arg("--demos")
            .arg(&demos)
            .arg("--run-dir")
            .arg(dir.path().join("run"))
            .arg("--no-progress")
            .output()
            .unwrap(),
    );
    assert!(
        stderr.contains("demonstrations are of scenario `lava-3`") && stderr.contains("`lava-2`"),
        "the error names both scenarios: {stderr}"
    );
}

#[test]
fn an_actor_over_grpc_and_one_over_shared_memory_in_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "mixed", "mappo", 3 * 4096);
    // With an ingest token: the learner requires it and the gRPC actor, reading the same run
    // config, sends it (`[transport]` is the file's last section).
    let mut text = std::fs::read_to_string(&config).unwrap();
    text.push_str("grpc_token = \"mixed-run-token\"\n");
    std::fs::write(&config, text).unwrap();
    let run_dir = dir.path().join("run");
    let summary = train(&config, &run_dir, &["--grpc-actors", "1"]);
    assert_both_routes(&summary, 3);
    let log = std::fs::read_to_string(run_dir.join("logs/actor-1.log")).unwrap();
    // The log line is `actor started ... route="grpc"` (with colour codes between the words).
    assert!(
        log.lines()
            .any(|l| l.contains("actor started") && l.contains("\"grpc\"")),
        "{log}"
    );
}

#[test]
fn a_run_with_tls_on_the_discriminator_service_and_the_ingest() {
    let dir = tempfile::tempdir().unwrap();
    let certs = dir.path().join("certs");
    let made = common::ok_json(common::pegmarl([
        "tls".as_ref(),
        "self-signed".as_ref(),
        "--name".as_ref(),
        "127.0.0.1".as_ref(),
        "--out".as_ref(),
        certs.as_os_str(),
    ]));
    assert_eq!(made["names"], serde_json::json!(["127.0.0.1"]));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(certs.join("key.pem"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600, "the key is private: {mode:o}");
    }
    // A second run does not overwrite the pair without --force.
    let again = common::pegmarl([
        "tls".as_ref(),
        "self-signed".as_ref(),
        "--out".as_ref(),
        certs.as_os_str(),
    ]);
    assert!(failed(again).contains("--force"));

    let config = write_config(dir.path(), "tls", "pegmarl", 2 * 4096);
    let (cert, key) = (certs.join("cert.pem"), certs.join("key.pem"));
    let mut text = std::fs::read_to_string(&config).unwrap();
    for section in ["transport.grpc_tls", "service.tls"] {
        text.push_str(&format!(
            "[{section}]\ncert = {:?}\nkey = {:?}\n",
            cert.display().to_string(),
            key.display().to_string()
        ));
    }
    std::fs::write(&config, text).unwrap();
    let run_dir = dir.path().join("run");
    let summary = train(&config, &run_dir, &["--grpc-actors", "1"]);
    assert_both_routes(&summary, 2);
    // Both services said they serve TLS (`tls=true` in their start lines).
    for (log, line) in [
        ("discriminator", "discriminator service listening"),
        ("learner", "learner grpc ingest listening"),
    ] {
        let text = without_colour(
            &std::fs::read_to_string(run_dir.join(format!("logs/{log}.log"))).unwrap(),
        );
        assert!(
            text.lines()
                .any(|l| l.contains(line) && l.contains(" tls=true")),
            "{log}: {text}"
        );
    }
}

/// `text` without the ANSI colour sequences (`ESC [ ... m`) of the human-readable log format.
fn without_colour(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c == 'm' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// `pegmarl train --resume` without the original flags continues the same run with its own
/// config.toml (scenario, mode, seed, run id), and `--steps` extends it; a flag that would
/// change the config, or shorten the run, is refused naming the field, and nothing is written;
/// `--actors` changes only who collects the batch. Logs are appended per launch and
/// summary.json holds every launch and the whole run's totals.
#[test]
fn a_resumed_run_keeps_its_own_config_and_only_steps_may_extend_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "resume_own", "mappo", 8192);
    let run_dir = dir.path().join("run");
    train(&config, &run_dir, &[]);
    let run = run_dir.to_str().unwrap();
    let own = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    let rows = || {
        std::fs::read_to_string(run_dir.join("metrics.csv"))
            .unwrap()
            .lines()
            .count()
    };
    let rows_before = rows();

    for (flags, field) in [
        (vec!["--seed", "99"], "`seed` would change from 3 to 99"),
        (vec!["--set", "ppo.lr=0.5"], "`ppo.lr` would change"),
        (vec!["--scenario", "lava-3"], "`scenario` would change"),
        (vec!["--steps", "4096"], "would shorten the run"),
        (
            vec!["--set", "actors.chunks_per_iteration=4"],
            "`actors.chunks_per_iteration` would change from 2 to 4",
        ),
    ] {
        let mut args = vec!["train", "--run-dir", run, "--resume", "--no-progress"];
        args.extend(flags.iter());
        let err = failed(common::pegmarl(&args));
        assert!(err.contains(field), "{flags:?}: {err}");
    }
    assert_eq!(
        std::fs::read_to_string(run_dir.join("config.toml")).unwrap(),
        own
    );
    assert_eq!(rows(), rows_before, "a refused resume wrote nothing");

    // No flags but --steps: the same run, extended.
    let out = common::pegmarl([
        "train",
        "--run-dir",
        run,
        "--resume",
        "--steps",
        "16384",
        "--no-progress",
    ]);
    common::ok(&out);
    let resumed = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    let without_steps = |t: &str| {
        t.lines()
            .filter(|l| !l.starts_with("total_env_steps"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(
        without_steps(&resumed),
        without_steps(&own),
        "the run's own config"
    );
    assert!(resumed.contains("total_env_steps = 16384"), "{resumed}");
    let last = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    let last_steps: u64 = last
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        last_steps >= 16384,
        "the run went on to the new budget: {last_steps}"
    );

    // `--actors` changes how many actors collect the batch, not the batch: one actor now
    // collects both chunks of every iteration.
    let out = common::pegmarl([
        "train",
        "--run-dir",
        run,
        "--resume",
        "--actors",
        "1",
        "--steps",
        "24576",
        "--no-progress",
    ]);
    common::ok(&out);
    let one = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    assert!(
        one.contains("count = 1\n") && one.contains("chunks_per_iteration = 2\n"),
        "{one}"
    );
    let metrics = std::fs::read_to_string(run_dir.join("metrics.csv")).unwrap();
    let header: Vec<&str> = metrics.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = metrics
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 6, "{metrics}");
    for r in &rows {
        assert_eq!(r[col("batch_steps")], "4096", "{r:?}");
    }
    for r in &rows[4..] {
        assert_eq!(r[col("actor_ids")], "0 0", "{r:?}");
    }

    // Each launch appended its part to the logs (the refused resumes started nothing), and
    // summary.json keeps every launch's reports with the whole run's totals.
    let log = std::fs::read_to_string(run_dir.join("logs/learner.log")).unwrap();
    assert_eq!(
        log.matches("=== pegmarl train: learner started").count(),
        3,
        "{log}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        summary["segments"].as_array().unwrap().len(),
        3,
        "{summary}"
    );
    let whole = &summary["whole_run"];
    assert_eq!(whole["segments"], 3, "{summary}");
    assert_eq!(whole["iterations"], 6, "{summary}");
    assert_eq!(whole["env_steps"], 24576, "{summary}");
    // Two chunks in each of the six iterations, whichever actors collected them.
    assert_eq!(whole["chunks_used"], 12, "{summary}");
}

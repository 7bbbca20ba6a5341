//! `pegmarl demos collect | import | inspect` end to end with the real executable, and a short
//! `pegmarl train --demos` on a collected suboptimal set.

mod common;

use common::{failed, ok_json, pegmarl, train};
use std::path::Path;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn suboptimal_bfs_set_is_inspected_and_trained_on() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("sub");
    let collected = ok_json(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "lava-2",
        "--source",
        "bfs",
        "--quality",
        "suboptimal",
        "--episodes",
        "100",
        "--seed",
        "1",
        "--out",
        p(&demos),
    ]));
    assert_eq!(collected["manifest"]["num_agents"], 2, "{collected}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(demos.join("collection.json")).unwrap())
            .unwrap();
    assert_eq!(record["quality"], "suboptimal");
    let eps = record["agents"][0]["epsilon"].as_f64().unwrap();
    assert!(eps > 0.0 && eps < 1.0, "{record}");

    let report = ok_json(pegmarl(["demos", "inspect", p(&demos), "--json"]));
    let agents = report["agents"].as_array().unwrap();
    assert_eq!(agents.len(), 2);
    for (i, a) in agents.iter().enumerate() {
        assert_eq!(a["agent"], i as u64);
        assert_eq!(a["episodes"], 100);
        assert!(a["samples"].as_u64().unwrap() >= 100 * 18 / 2, "{a}");
        let mean = a["mean_return"].as_f64().unwrap();
        // Half of 8.38, give or take sampling noise of 100 episodes.
        assert!((2.5..6.0).contains(&mean), "{a}");
        assert_eq!(a["min_return"], 0.0, "some episode ends in lava: {a}");
        assert!(a["max_return"].as_f64().unwrap() <= 8.38 + 1e-5);
    }
    assert!(demos.join("heatmap.png").exists());

    // The set trains: a pegmarl run of one iteration reads it in the discriminator service.
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        format!(
            "scenario = \"lava-2\"\nmode = \"pegmarl\"\ntotal_env_steps = 4096\n\
             [actors]\ncount = 1\nenvs_per_actor = 8\n\
             [transport]\nprefix = \"t{}_demos\"\nrun_id = \"demos\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let run_dir = dir.path().join("run");
    let summary = train(&config, &run_dir, &["--demos", p(&demos)]);
    assert_eq!(summary["learner"]["iterations"], 1, "{summary}");
    let resolved = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    assert!(resolved.contains("demos = "), "{resolved}");
}

#[test]
fn plain_files_import_agent_by_agent() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    // door-easy: red (2,0) → (2,6) through the door (6 moves); green (2,5) → (2,9) via the gap.
    let s0 = write("s0.txt", "2 0\n2 1\n2 2\n2 3\n2 4\n2 5\n2 0\n2 1\n");
    let a0 = write("a0.txt", "1\n1\n1\n1\n1\n1\n1\n1\n");
    let s1 = write("s1.txt", "2 5\n2 6\n1 6\n0 6\n0 7\n0 8\n1 8\n2 8\n");
    let a1 = write("a1.txt", "1\n3\n3\n1\n1\n2\n2\n1\n");
    let out = dir.path().join("imported");
    let import = |agent: &str, s: &Path, a: &Path| {
        ok_json(pegmarl([
            "demos",
            "import",
            "--scenario",
            "door-easy",
            "--agent",
            agent,
            "--states",
            p(s),
            "--actions",
            p(a),
            "--out",
            p(&out),
        ]))
    };
    let first = import("0", &s0, &a0);
    assert_eq!(first["episodes"], 2, "{first}");
    assert_eq!(first["missing_agents"], serde_json::json!([1]));
    assert!(first["manifest"].is_null());
    assert!(!out.join("manifest.json").exists());
    let second = import("1", &s1, &a1);
    assert_eq!(second["missing_agents"], serde_json::json!([]));
    assert!(out.join("manifest.json").exists());

    let report = ok_json(pegmarl(["demos", "inspect", p(&out), "--json"]));
    let a = &report["agents"];
    // Red: one success in 6 steps (10 − 0.54) and one episode cut after 2 steps (0).
    assert_eq!(a[0]["samples"], 8);
    assert!(
        (a[0]["max_return"].as_f64().unwrap() - 9.46).abs() < 1e-5,
        "{report}"
    );
    assert_eq!(a[0]["min_return"], 0.0);
    assert!(
        (a[1]["mean_return"].as_f64().unwrap() - 9.28).abs() < 1e-5,
        "{report}"
    );

    // A corrupt file names itself and the line.
    let bad = write("bad.txt", "2 0\n2 1\n2 x\n");
    let err = failed(pegmarl([
        "demos",
        "import",
        "--scenario",
        "door-easy",
        "--agent",
        "0",
        "--states",
        p(&bad),
        "--actions",
        p(&a0),
        "--out",
        p(&dir.path().join("never")),
    ]));
    assert!(err.contains("bad.txt:3"), "{err}");
}

#[test]
fn ppo_source_trains_in_each_personalized_mdp_on_a_small_budget() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("demos.toml");
    // A short task and a loose criterion so the test takes seconds.
    std::fs::write(
        &config,
        "[solve]\nsuccess_rate = 0.9\nreturn_fraction = 0.8\neval_episodes = 20\n\
         check_every = 2\nmax_env_steps = 400000\n[ppo]\nbuffer_steps = 1024\nlr = 0.003\n",
    )
    .unwrap();
    let out_dir = dir.path().join("ppo");
    let collected = ok_json(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "door-easy",
        "--source",
        "ppo",
        "--episodes",
        "20",
        "--config",
        p(&config),
        "--out",
        p(&out_dir),
    ]));
    for a in collected["agents"].as_array().unwrap() {
        // Sampled rollouts of a policy that met 0.8 × the optimal return.
        assert!(a["mean_return"].as_f64().unwrap() > 5.0, "{collected}");
    }
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("collection.json")).unwrap())
            .unwrap();
    assert_eq!(record["training"].as_array().unwrap().len(), 2, "{record}");
    assert!(out_dir.join("ppo/agent1/attempt0/learner.ckpt").exists());
}

/// The paper's suboptimal sets (`--method checkpoint`, the default for `--source ppo`): a set of
/// 10 episodes per agent from the earliest checkpoint in the band, its own mean return (as
/// `demos inspect` replays it) in the band too.
#[test]
fn ppo_checkpoint_set_lies_in_the_requested_return_band() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("demos.toml");
    // A short task and a fast PPO, so the test takes seconds; band 0.35–0.65 × optimal.
    std::fs::write(
        &config,
        "[ppo]\nbuffer_steps = 1024\nlr = 0.003\n\
         [suboptimal]\nband = 0.15\nsearch_episodes = 40\nmax_env_steps = 400000\n",
    )
    .unwrap();
    let out_dir = dir.path().join("ckpt");
    ok_json(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "door-easy",
        "--source",
        "ppo",
        "--quality",
        "suboptimal",
        "--episodes",
        "10",
        "--seed",
        "2",
        "--config",
        p(&config),
        "--out",
        p(&out_dir),
    ]));
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("collection.json")).unwrap())
            .unwrap();
    assert_eq!(record["method"], "checkpoint", "{record}");
    assert_eq!(record["quality"], "suboptimal");
    let report = ok_json(pegmarl(["demos", "inspect", p(&out_dir), "--json"]));
    // BFS returns of door-easy's personalized MDPs: red 6 moves, green 8.
    for (a, optimal) in [9.46, 9.28].into_iter().enumerate() {
        let agent = &record["agents"][a];
        let band = &agent["band"];
        let (low, high) = (
            band["low"].as_f64().unwrap(),
            band["high"].as_f64().unwrap(),
        );
        assert!(
            (band["optimal_return"].as_f64().unwrap() - optimal).abs() < 1e-5,
            "{band}"
        );
        assert!((low - 0.35 * optimal).abs() < 1e-5 && (high - 0.65 * optimal).abs() < 1e-5);
        let ckpt = &agent["checkpoint"];
        let ckpt_return = ckpt["mean_return"].as_f64().unwrap();
        assert!((low..=high).contains(&ckpt_return), "{ckpt}");
        assert!(ckpt["env_steps"].as_u64().unwrap() >= 1024, "{ckpt}");
        let kept = agent["recordings"].as_array().unwrap().last().unwrap();
        assert_eq!(kept["in_band"], true, "{agent}");
        // The set as replayed in the personalized MDP.
        let inspected = &report["agents"][a];
        assert_eq!(inspected["episodes"], 10);
        let mean = inspected["mean_return"].as_f64().unwrap();
        assert!(
            (low..=high).contains(&mean),
            "agent {a}: {mean} not in [{low}, {high}]"
        );
        assert!((mean - kept["mean_return"].as_f64().unwrap()).abs() < 1e-4);
        // The whole search is recorded: every evaluation before the checkpoint is outside.
        let training = &record["training"][a];
        let evaluations = training["attempts"].as_array().unwrap().last().unwrap()["evaluations"]
            .as_array()
            .unwrap()
            .clone();
        assert_eq!(evaluations.last().unwrap(), ckpt);
        for e in &evaluations[..evaluations.len() - 1] {
            let r = e["mean_return"].as_f64().unwrap();
            assert!(
                !(low..=high).contains(&r),
                "an earlier checkpoint was in the band: {e}"
            );
        }
    }

    // The BFS expert has no checkpoints.
    let err = failed(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "door-easy",
        "--quality",
        "suboptimal",
        "--method",
        "checkpoint",
        "--out",
        p(&dir.path().join("never")),
    ]));
    assert!(err.contains("--source ppo"), "{err}");
}

#[test]
fn joint_demos_come_from_one_run_or_one_run_per_agent() {
    let dir = tempfile::tempdir().unwrap();
    // Two tiny mappo runs of lava-2 (one iteration each) provide checkpoints.
    let mut runs = Vec::new();
    for seed in [1, 2] {
        let config = dir.path().join(format!("run{seed}.toml"));
        std::fs::write(
            &config,
            format!(
                "scenario = \"lava-2\"\nmode = \"mappo\"\nseed = {seed}\ntotal_env_steps = 4096\n\
                 [actors]\ncount = 1\nenvs_per_actor = 8\n\
                 [transport]\nprefix = \"t{}_joint{seed}\"\nrun_id = \"joint{seed}\"\n",
                std::process::id()
            ),
        )
        .unwrap();
        let run_dir = dir.path().join(format!("run{seed}"));
        train(&config, &run_dir, &[]);
        runs.push(run_dir);
    }
    let co = dir.path().join("co");
    let collected = ok_json(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "lava-2",
        "--source",
        "joint",
        "--policy",
        p(&runs[0]),
        "--episodes",
        "10",
        "--out",
        p(&co),
    ]));
    assert!(
        collected["manifest"]["source"]
            .as_str()
            .unwrap()
            .contains("co-trained"),
        "{collected}"
    );
    let report = ok_json(pegmarl(["demos", "inspect", p(&co), "--json"]));
    for a in report["agents"].as_array().unwrap() {
        // The full observation of lava-2: both agents' positions.
        assert_eq!(a["state_dims"], 4, "{report}");
        assert_eq!(a["view"], "observation");
        assert_eq!(a["returns_from"], "stored-rewards");
        assert_eq!(a["episodes"], 10);
    }
    let nonco = dir.path().join("nonco");
    let both = format!("{},{}", p(&runs[0]), p(&runs[1]));
    let collected = ok_json(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "lava-2",
        "--source",
        "joint",
        "--policy",
        &both,
        "--episodes",
        "10",
        "--out",
        p(&nonco),
    ]));
    assert!(
        collected["manifest"]["source"]
            .as_str()
            .unwrap()
            .contains("non-co-trained"),
        "{collected}"
    );
    // Which weights acted: non-co-trained agent 0 has the co-trained set's agent-0 network
    // (both from run 1), agent 1 run 2's own — not run 1's.
    let record = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("collection.json")).unwrap())
            .unwrap()
    };
    let (co_rec, nonco_rec) = (record(&co), record(&nonco));
    let fingerprint = |r: &serde_json::Value, i: usize| {
        r["agents"][i]["policy_fingerprint"]
            .as_str()
            .unwrap()
            .to_owned()
    };
    assert_eq!(fingerprint(&nonco_rec, 0), fingerprint(&co_rec, 0));
    assert_ne!(fingerprint(&nonco_rec, 1), fingerprint(&co_rec, 1));
    for i in 0..2 {
        assert_eq!(
            nonco_rec["agents"][i]["policy_from"]["run_dir"],
            p(&runs[i]),
            "{nonco_rec}"
        );
        assert_eq!(co_rec["agents"][i]["policy_from"]["run_dir"], p(&runs[0]));
    }
    let rate = nonco_rec["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate), "{nonco_rec}");
    // `demos inspect` reports the set's success (win) rate from its collection record.
    let inspected = ok_json(pegmarl(["demos", "inspect", p(&nonco), "--json"]));
    assert_eq!(
        inspected["success_rate"].as_f64(),
        Some(rate),
        "{inspected}"
    );
    // A run of another scenario is refused, naming it.
    let err = failed(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "lava-3",
        "--source",
        "joint",
        "--policy",
        p(&runs[0]),
        "--out",
        p(&dir.path().join("never")),
    ]));
    assert!(err.contains("is a run of `lava-2`"), "{err}");
}

/// `--target-win-rate` chooses among the kept checkpoints of `checkpoint_history = true`: the
/// one whose evaluated success rate is closest to the target, recorded with every candidate; a
/// run that keeps none is refused, saying how to keep them.
#[test]
fn target_win_rate_takes_the_kept_checkpoint_closest_to_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        format!(
            "scenario = \"lava-2\"\nmode = \"mappo\"\nseed = 3\ntotal_env_steps = 12288\n\
             checkpoint_every = 1\ncheckpoint_history = true\n\
             [actors]\ncount = 1\nenvs_per_actor = 8\n\
             [transport]\nprefix = \"t{}_target\"\nrun_id = \"target\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let run_dir = dir.path().join("run");
    train(&config, &run_dir, &[]);
    let kept: Vec<_> = std::fs::read_dir(run_dir.join("checkpoints/history"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert!(
        kept.contains(&"learner-00000001.ckpt".to_owned()) && kept.len() >= 3,
        "{kept:?}"
    );
    let out = dir.path().join("set");
    ok_json(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "lava-2",
        "--source",
        "joint",
        "--policy",
        p(&run_dir),
        "--target-win-rate",
        "0.3",
        "--target-eval-episodes",
        "20",
        "--episodes",
        "5",
        "--out",
        p(&out),
    ]));
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("collection.json")).unwrap())
            .unwrap();
    let choice = &record["runs"][0]["target_win_rate_choice"];
    let candidates = choice["candidates"].as_array().unwrap();
    assert_eq!(candidates.len(), kept.len(), "{choice}");
    let distance = |c: &serde_json::Value| (c[1].as_f64().unwrap() - 0.3).abs();
    let best = candidates
        .iter()
        .map(distance)
        .fold(f64::INFINITY, f64::min);
    let chosen = candidates
        .iter()
        .find(|c| c[0] == choice["iteration"])
        .unwrap();
    assert_eq!(distance(chosen), best, "{choice}");
    assert_eq!(record["runs"][0]["policy_version"], choice["iteration"]);

    // A run without kept checkpoints is refused, naming the setting.
    std::fs::remove_dir_all(run_dir.join("checkpoints/history")).unwrap();
    let err = failed(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "lava-2",
        "--source",
        "joint",
        "--policy",
        p(&run_dir),
        "--target-win-rate",
        "0.3",
        "--out",
        p(&dir.path().join("never")),
    ]));
    assert!(err.contains("checkpoint_history=true"), "{err}");
}

/// A combat map's joint set is inspected like any other (no heatmap: the battlefield has
/// none), with the win rate of its recorded episodes.
#[test]
fn a_combat_joint_set_is_inspected_with_its_win_rate() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        format!(
            "scenario = \"smax-3s_vs_4z\"\nmode = \"mappo\"\nseed = 2\ntotal_env_steps = 2048\n\
             [ppo]\nbuffer_steps = 2048\n\
             [actors]\ncount = 1\nenvs_per_actor = 8\n\
             [transport]\nprefix = \"t{}_smaxjoint\"\nrun_id = \"smaxjoint\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let run_dir = dir.path().join("run");
    train(&config, &run_dir, &[]);
    let set = dir.path().join("set");
    ok_json(pegmarl([
        "demos",
        "collect",
        "--scenario",
        "smax-3s_vs_4z",
        "--source",
        "joint",
        "--policy",
        p(&run_dir),
        "--episodes",
        "4",
        "--out",
        p(&set),
    ]));
    let report = ok_json(pegmarl(["demos", "inspect", p(&set), "--json"]));
    assert!(report["heatmap"].is_null(), "{report}");
    let rate = report["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate), "{report}");
    for a in report["agents"].as_array().unwrap() {
        assert_eq!(a["view"], "observation");
        assert_eq!(a["episodes"], 4);
    }
}

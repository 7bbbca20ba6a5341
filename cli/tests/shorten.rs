//! `PEGMARL_MAX_STEPS` and `PEGMARL_MAX_EPISODES` (pegmarl_core::config::shorten), the
//! documented way to shorten a command line (scripts/check_docs.sh runs the docs with them):
//! a run's budget and an episode count are capped, the run's config.toml holds the budget it
//! ran, and a bad value is refused naming the variable.

mod common;

use common::{failed, ok_json};
use std::process::Command;

fn pegmarl(vars: &[(&str, &str)], args: &[&str]) -> std::process::Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_pegmarl"));
    cmd.env_remove("PEGMARL_MAX_STEPS")
        .env_remove("PEGMARL_MAX_EPISODES");
    for (k, v) in vars {
        cmd.env(k, v);
    }
    cmd.args(args).output().unwrap()
}

#[test]
fn max_episodes_caps_an_episode_count_and_a_bad_value_names_the_variable() {
    let args = [
        "env",
        "baseline",
        "--scenario",
        "smax-3s_vs_4z",
        "--episodes",
        "1000",
        "--json",
    ];
    let b = ok_json(pegmarl(&[("PEGMARL_MAX_EPISODES", "3")], &args));
    assert_eq!(b["episodes"], 3, "{b}");
    // A cap above the count changes nothing.
    let eval_args = [
        "env",
        "baseline",
        "--scenario",
        "smax-3s_vs_4z",
        "--episodes",
        "2",
        "--json",
    ];
    let b = ok_json(pegmarl(&[("PEGMARL_MAX_EPISODES", "50")], &eval_args));
    assert_eq!(b["episodes"], 2, "{b}");
    let err = failed(pegmarl(&[("PEGMARL_MAX_EPISODES", "ten")], &args));
    assert!(
        err.contains("PEGMARL_MAX_EPISODES") && err.contains("ten"),
        "{err}"
    );
}

#[test]
fn max_steps_caps_the_budget_of_a_run_and_its_config_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let prefix = format!("shorten{}", std::process::id());
    let out = pegmarl(
        &[("PEGMARL_MAX_STEPS", "8192")],
        &[
            "train",
            "--scenario",
            "lava-2",
            "--mode",
            "mappo",
            "--actors",
            "1",
            "--steps",
            "2000000",
            "--no-progress",
            "--set",
            &format!("transport.prefix=\"{prefix}\""),
            "--run-dir",
            run_dir.to_str().unwrap(),
        ],
    );
    common::ok(&out);
    let config = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    assert!(config.contains("total_env_steps = 8192"), "{config}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    let steps = summary["learner"]["env_steps"].as_u64().unwrap();
    assert!((8192..2_000_000).contains(&steps), "{summary}");
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("shortened by the environment"), "{log}");
}

//! `pegmarl eval` end to end: a tiny mappo run through `pegmarl train`, then its policies
//! evaluated for exactly the requested number of episodes.

mod common;

use common::{failed, ok_json, pegmarl, train};

#[test]
fn eval_counts_exactly_the_requested_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("mappo.toml");
    std::fs::write(
        &config,
        format!(
            "scenario = \"lava-2\"\nmode = \"mappo\"\nseed = 2\ntotal_env_steps = 4096\n\
             [actors]\ncount = 1\nenvs_per_actor = 8\n\
             [transport]\nprefix = \"t{}_eval\"\nrun_id = \"eval\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let run_dir = dir.path().join("run");
    train(&config, &run_dir, &[]);
    let run_dir = run_dir.to_str().unwrap();
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--run-dir", run_dir, "--json"];
        args.extend_from_slice(extra);
        ok_json(pegmarl(args))
    };
    // The default (100, as --help says), counts that are not a multiple of the 64 envs
    // stepped together, and one episode. A policy trained for one iteration mostly wanders
    // until lava-2's time limit, so episodes end at different times in different envs.
    let default = eval(&[]);
    assert_eq!(default["episodes"], 100, "{default}");
    for n in ["1", "3", "65", "100", "130"] {
        let report = eval(&["--episodes", n]);
        assert_eq!(
            report["episodes"].as_u64(),
            Some(n.parse().unwrap()),
            "{report}"
        );
        assert!(report["mean_return"].is_number(), "{report}");
    }
    // Same seed, same episodes: the default run is the --episodes 100 run.
    assert_eq!(default, eval(&["--episodes", "100"]));
    let stderr = failed(pegmarl(["eval", "--run-dir", run_dir, "--episodes", "0"]));
    assert!(stderr.contains("--episodes must be at least 1"), "{stderr}");
}

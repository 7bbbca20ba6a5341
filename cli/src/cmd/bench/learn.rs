//! `pegmarl bench learn`: time to solve. Per seed, a real `pegmarl train` (the service, the
//! learner and the actors as separate processes) until the run meets the RESULTS bar — the
//! 10-iteration moving averages of the mean return and the success rate reach 0.9 × the
//! scenario's oracle return and 90 % (success alone where there is no oracle) — then stopped
//! with SIGINT; the wall-clock seconds and env steps to the bar per seed and their medians.

use anyhow::{Context, bail, ensure};
use clap::Args;
use pegmarl_core::env::scenario_spec;
use pegmarl_core::mode::Mode;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Options of `pegmarl bench learn`.
#[derive(Debug, Args)]
pub struct LearnBenchArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Scenario of the runs.
    #[arg(long, default_value = "lava-4")]
    scenario: String,
    /// Algorithm of the runs.
    #[arg(long, default_value = "pegmarl")]
    mode: Mode,
    /// Demonstrations: `suboptimal` (per seed s the paper-style set SETS_DIR/<scenario>-ckpt-s<s>,
    /// made with `pegmarl demos collect --source ppo --quality suboptimal --episodes 20 --seed s`
    /// when it is missing), `optimal` (BFS-expert sets generated on the fly) or a directory
    /// used for every seed.
    #[arg(long, default_value = "suboptimal")]
    demos: DemosArg,
    /// Where the suboptimal sets are kept (the directory docs/RESULTS.md uses).
    #[arg(long, default_value = "runs/demos")]
    sets_dir: PathBuf,
    /// Seeds 1..=N.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=20))]
    seeds: u64,
    /// Env-step budget of each run: a run that has not met the bar by then counts as not
    /// solved.
    #[arg(long, default_value_t = 2_000_000, value_parser = clap::value_parser!(u64).range(16_384..=100_000_000))]
    steps: u64,
    /// Actor processes per run.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=64))]
    actors: u32,
    /// Override a field of the preset, as `pegmarl train --set` does (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Keep the runs under this directory (one `seed<N>` each) instead of a temporary one.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `--demos`: which demonstrations the runs learn from.
#[derive(Debug, Clone)]
enum DemosArg {
    Suboptimal,
    Optimal,
    Dir(PathBuf),
}

impl std::str::FromStr for DemosArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "suboptimal" => DemosArg::Suboptimal,
            "optimal" => DemosArg::Optimal,
            dir => DemosArg::Dir(PathBuf::from(dir)),
        })
    }
}

/// Moving-average window of the bar, in iterations (docs/RESULTS.md, summarize.py).
pub const BAR_WINDOW: usize = 10;
/// Fraction of the oracle return the moving average must reach.
pub const BAR_RETURN_FRACTION: f64 = 0.9;
/// Success rate the moving average must reach.
pub const BAR_SUCCESS: f64 = 0.9;
/// How often a run's metrics.csv is read while it trains.
const POLL: Duration = Duration::from_millis(200);
/// How long a stopped run may take to write its checkpoint and exit.
const STOP_PATIENCE: Duration = Duration::from_secs(30);

/// What one seed's run reached.
#[derive(Debug, Clone, serde::Serialize)]
struct SeedResult {
    seed: u64,
    /// Seconds from starting `pegmarl train` until the metrics row that met the bar was read.
    seconds_to_bar: Option<f64>,
    /// The learner's own clock (`wall_s`) at that row.
    learner_seconds_to_bar: Option<f64>,
    env_steps_to_bar: Option<u64>,
    /// Env steps trained when the run ended.
    env_steps: u64,
    /// Where the run is kept (`--out`; none in a temporary directory).
    run_dir: Option<String>,
}

/// One metrics.csv row as the bar reads it.
#[derive(Debug, Clone, Copy)]
struct Row {
    env_steps: f64,
    wall_s: f64,
    mean_return: f64,
    success_rate: f64,
}

/// The first row at which the [`BAR_WINDOW`]-row moving averages (rows without episodes, `NaN`,
/// left out) reach `target_return` (when given) and [`BAR_SUCCESS`].
fn bar_row(rows: &[Row], target_return: Option<f64>) -> Option<Row> {
    let mean = |values: &mut dyn Iterator<Item = f64>| {
        let (sum, n) = values
            .filter(|v| !v.is_nan())
            .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
        if n == 0 { f64::NAN } else { sum / n as f64 }
    };
    (0..rows.len())
        .map(|i| {
            let window = &rows[i.saturating_sub(BAR_WINDOW - 1)..=i];
            let ret = mean(&mut window.iter().map(|r| r.mean_return));
            let suc = mean(&mut window.iter().map(|r| r.success_rate));
            (rows[i], ret, suc)
        })
        .find(|&(_, ret, suc)| suc >= BAR_SUCCESS && target_return.is_none_or(|t| ret >= t))
        .map(|(row, _, _)| row)
}

/// The rows of a run's metrics.csv so far (none while it does not exist or a line is being
/// written).
fn read_rows(run_dir: &Path) -> Vec<Row> {
    let Ok([ret, suc, wall]) =
        crate::cmd::plot::read_metrics(run_dir, ["mean_return", "success_rate", "wall_s"])
    else {
        return Vec::new();
    };
    ret.iter()
        .zip(&suc)
        .zip(&wall)
        .map(|((&(steps, r), &(_, s)), &(_, w))| Row {
            env_steps: steps,
            wall_s: w,
            mean_return: r,
            success_rate: s,
        })
        .collect()
}

/// Runs the benchmark and prints the figures.
pub fn run(args: &LearnBenchArgs) -> anyhow::Result<()> {
    let spec = scenario_spec(&args.scenario)?;
    let target_return = spec
        .oracle_return
        .map(|o| BAR_RETURN_FRACTION * f64::from(o));
    let temp = tempfile::tempdir().context("creating a temporary directory for the runs")?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| temp.path().to_path_buf());
    let exe = std::env::current_exe().context("locating the pegmarl executable")?;
    let mut results = Vec::new();
    for seed in 1..=args.seeds {
        let demos = demos_for(args, &exe, seed)?;
        let run_dir = out.join(format!("seed{seed}"));
        ensure!(
            !run_dir.join("metrics.csv").exists(),
            "{} already holds a run",
            run_dir.display()
        );
        let result = train_to_bar(args, &exe, seed, demos.as_deref(), &run_dir, target_return)?;
        tracing::info!(seed, seconds_to_bar = ?result.seconds_to_bar, env_steps_to_bar = ?result.env_steps_to_bar, "seed done");
        results.push(result);
    }
    print(args, target_return, &results)
}

/// The demonstration directory of `seed`'s run (`None`: the scenario's on-the-fly BFS sets),
/// making a missing suboptimal set first.
fn demos_for(args: &LearnBenchArgs, exe: &Path, seed: u64) -> anyhow::Result<Option<PathBuf>> {
    match &args.demos {
        DemosArg::Optimal => Ok(None),
        DemosArg::Dir(dir) => Ok(Some(dir.clone())),
        DemosArg::Suboptimal => {
            let dir = args
                .sets_dir
                .join(format!("{}-ckpt-s{seed}", args.scenario));
            if !dir.join("manifest.json").exists() {
                tracing::info!(set = %dir.display(), "making the suboptimal set (single-agent PPO to half the optimal return)");
                let status = Command::new(exe)
                    .args(["demos", "collect", "--scenario", &args.scenario])
                    .args([
                        "--source",
                        "ppo",
                        "--quality",
                        "suboptimal",
                        "--episodes",
                        "20",
                    ])
                    .arg("--seed")
                    .arg(seed.to_string())
                    .arg("--out")
                    .arg(&dir)
                    .stdout(Stdio::null())
                    .status()
                    .context("running pegmarl demos collect")?;
                ensure!(
                    status.success(),
                    "making {} failed: {status}",
                    dir.display()
                );
            }
            Ok(Some(dir))
        }
    }
}

/// One `pegmarl train` run, stopped once it meets the bar (or at its budget).
fn train_to_bar(
    args: &LearnBenchArgs,
    exe: &Path,
    seed: u64,
    demos: Option<&Path>,
    run_dir: &Path,
    target_return: Option<f64>,
) -> anyhow::Result<SeedResult> {
    let mut command = Command::new(exe);
    command
        .args([
            "train",
            "--scenario",
            &args.scenario,
            "--mode",
            args.mode.as_str(),
        ])
        .arg("--seed")
        .arg(seed.to_string())
        .arg("--steps")
        .arg(args.steps.to_string())
        .arg("--actors")
        .arg(args.actors.to_string())
        .arg("--run-dir")
        .arg(run_dir)
        .args(["--no-progress", "--json"])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    if let Some(d) = demos {
        command.arg("--demos").arg(d);
    }
    for s in &args.set {
        command.arg("--set").arg(s);
    }
    let started = Instant::now();
    let mut child = command.spawn().context("starting pegmarl train")?;
    let hit = watch(&mut child, run_dir, target_return, started)?;
    if hit.is_some() {
        interrupt(&child);
    }
    wait_patiently(&mut child)?;
    let rows = read_rows(run_dir);
    let env_steps = rows.last().map_or(0, |r| r.env_steps as u64);
    Ok(SeedResult {
        seed,
        seconds_to_bar: hit.map(|(_, s)| s),
        learner_seconds_to_bar: hit.map(|(r, _)| r.wall_s),
        env_steps_to_bar: hit.map(|(r, _)| r.env_steps as u64),
        env_steps,
        run_dir: args.out.is_some().then(|| run_dir.display().to_string()),
    })
}

/// Reads the run's metrics until it meets the bar (its row and the seconds since `started`)
/// or the process exits (`None`: the budget ran out first).
fn watch(
    child: &mut Child,
    run_dir: &Path,
    target_return: Option<f64>,
    started: Instant,
) -> anyhow::Result<Option<(Row, f64)>> {
    loop {
        if let Some(row) = bar_row(&read_rows(run_dir), target_return) {
            return Ok(Some((row, started.elapsed().as_secs_f64())));
        }
        if let Some(status) = child.try_wait()? {
            if !status.success() {
                bail!(
                    "pegmarl train exited with {status}; see {}",
                    run_dir.join("logs").display()
                );
            }
            return Ok(bar_row(&read_rows(run_dir), target_return)
                .map(|row| (row, started.elapsed().as_secs_f64())));
        }
        std::thread::sleep(POLL);
    }
}

fn interrupt(child: &Child) {
    // SAFETY: kill(2) with the pid of a child we spawned and have not waited for.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
}

/// Waits for a stopped (or finished) run; one that does not exit in time is killed.
fn wait_patiently(child: &mut Child) -> anyhow::Result<()> {
    let deadline = Instant::now() + STOP_PATIENCE;
    while child.try_wait()?.is_none() {
        if Instant::now() > deadline {
            child.kill().ok();
            bail!("pegmarl train did not stop within {STOP_PATIENCE:?} of SIGINT");
        }
        std::thread::sleep(POLL);
    }
    Ok(())
}

/// Median with `None` (never reached) above every number; `None` when the median is one.
fn median(values: &[Option<f64>]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().map(|x| x.unwrap_or(f64::INFINITY)).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return None;
    }
    let m = if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    };
    m.is_finite().then_some(m)
}

fn print(
    args: &LearnBenchArgs,
    target_return: Option<f64>,
    results: &[SeedResult],
) -> anyhow::Result<()> {
    let seconds: Vec<Option<f64>> = results.iter().map(|r| r.seconds_to_bar).collect();
    let steps: Vec<Option<f64>> = results
        .iter()
        .map(|r| r.env_steps_to_bar.map(|s| s as f64))
        .collect();
    let figures = serde_json::json!({
        "scenario": args.scenario,
        "mode": args.mode.as_str(),
        "demos": match &args.demos {
            DemosArg::Suboptimal => "suboptimal".to_owned(),
            DemosArg::Optimal => "optimal".to_owned(),
            DemosArg::Dir(d) => d.display().to_string(),
        },
        "bar": {
            "window": BAR_WINDOW,
            "return": target_return,
            "success": BAR_SUCCESS,
        },
        "budget_env_steps": args.steps,
        "actors": args.actors,
        "overrides": args.set,
        "seeds_at_bar": results.iter().filter(|r| r.seconds_to_bar.is_some()).count(),
        "median_seconds_to_bar": median(&seconds),
        "median_env_steps_to_bar": median(&steps),
        "per_seed": results,
    });
    if args.json {
        println!("{}", serde_json::to_string(&figures)?);
    } else {
        for r in results {
            println!(
                "seed {}: {} s, {} env steps to the bar ({} trained)",
                r.seed,
                r.seconds_to_bar.map_or("—".into(), |s| format!("{s:.1}")),
                r.env_steps_to_bar.map_or("—".into(), |s| s.to_string()),
                r.env_steps
            );
        }
        println!(
            "median: {} s, {} env steps",
            figures["median_seconds_to_bar"], figures["median_env_steps_to_bar"]
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(i: usize, ret: f64, suc: f64) -> Row {
        Row {
            env_steps: (i * 4096) as f64,
            wall_s: i as f64 * 0.1,
            mean_return: ret,
            success_rate: suc,
        }
    }

    #[test]
    fn the_bar_is_met_by_the_ten_row_moving_averages() {
        // 10 rows at 0: the averages climb only as good rows enter the window.
        let mut rows: Vec<Row> = (0..10).map(|i| row(i, 0.0, 0.0)).collect();
        rows.extend((10..30).map(|i| row(i, 8.0, 1.0)));
        let hit = bar_row(&rows, Some(7.54)).unwrap();
        // The window of row i holds rows i-9..=i; it needs all ten at 8.0 (9 of 10 give 7.2).
        assert_eq!(hit.env_steps, (19 * 4096) as f64);
        // Success alone (no oracle): 9 of 10 successful rows are 90 %.
        let hit = bar_row(&rows, None).unwrap();
        assert_eq!(hit.env_steps, (18 * 4096) as f64);
        // A row without episodes (NaN) is left out of its windows, not counted as 0: with the
        // last zero row empty, row 18's window holds nine rows at 8.0 and meets the bar.
        let mut sparse = rows.clone();
        sparse[9].mean_return = f64::NAN;
        sparse[9].success_rate = f64::NAN;
        assert_eq!(
            bar_row(&sparse, Some(7.54)).unwrap().env_steps,
            (18 * 4096) as f64
        );
        assert!(bar_row(&rows[..15], Some(7.54)).is_none());
    }

    #[test]
    fn a_seed_that_never_reaches_the_bar_is_above_every_number_in_the_median() {
        assert_eq!(median(&[Some(3.0), None, Some(1.0)]), Some(3.0));
        assert_eq!(median(&[Some(3.0), None, None]), None);
        assert_eq!(median(&[Some(2.0), Some(4.0)]), Some(3.0));
        assert_eq!(median(&[]), None);
    }
}

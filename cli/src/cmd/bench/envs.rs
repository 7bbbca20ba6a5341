//! `pegmarl bench envs`: env steps per second of lava-4, door-hard, coopnav-wall and
//! smax-5m_vs_6m with random actions, for a batch of envs and for a single env, on the calling
//! thread.
//!
//! An "env step" is one step of one env (all its agents move; in SMAX the heuristic enemies
//! choose and the world runs its 8 world steps). Random actions are drawn uniformly over every
//! action id before the clock starts (a pool of 64 joint actions per env, cycled) so the figure
//! measures the environments, not the action sampler; an SMAX attack that its mask would forbid
//! is a no-op, as in SMAX.
//!
//! Two clocks, as in the other benchmarks: `<scenario>_steps_per_s` divides by wall-clock time,
//! `<scenario>_steps_per_cpu_s` by the measuring thread's CPU time (what the code costs on one
//! core when a shared machine makes the thread wait for one). On an idle core the two agree.

use anyhow::{Context, ensure};
use clap::Args;
use pegmarl_core::env::make_vec_env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Scenarios measured, with the JSON key prefix of each.
const SCENARIOS: [(&str, &str); 4] = [
    ("lava-4", "lava_4"),
    ("door-hard", "door_hard"),
    ("coopnav-wall", "coopnav_wall"),
    ("smax-5m_vs_6m", "smax_5m_vs_6m"),
];

/// Steps of random actions generated per env before timing (cycled during the run).
const ACTION_POOL_STEPS: usize = 64;

/// Options of `pegmarl bench envs`.
#[derive(Debug, Args)]
pub struct EnvsArgs {
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Envs in the batched measurement.
    #[arg(long, default_value_t = 256)]
    pub envs: usize,
    /// Seconds each measurement runs (after a warm-up of a tenth of that).
    #[arg(long, default_value_t = 1.0)]
    pub seconds: f64,
    /// Seed of the envs and of the random actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// One measurement: env steps per second of wall time and of the thread's CPU time.
#[derive(Debug, Clone, Copy)]
struct Rate {
    wall: f64,
    cpu: f64,
}

/// Env steps per second of `scenario` with `num_envs` envs over about `seconds` of wall time.
fn measure(scenario: &str, num_envs: usize, seconds: f64, seed: u64) -> anyhow::Result<Rate> {
    let mut env = make_vec_env(scenario, num_envs, seed)?;
    let spec = env.spec().clone();
    let mut out = env.new_output();
    env.reset(&mut out)?;
    let per_step = num_envs * spec.num_agents;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xA5A5_A5A5);
    let pool: Vec<u8> = (0..ACTION_POOL_STEPS * per_step)
        .map(|_| rng.random_range(0..spec.num_actions as u8))
        .collect();
    // One measured call steps `block` times, so a single env is not dominated by the clock.
    let block = (65_536 / num_envs).max(1);
    let mut k = 0usize;
    let mut failure = None;
    let m = super::measure(seconds, || {
        for _ in 0..block {
            let actions = &pool[k * per_step..(k + 1) * per_step];
            if let Err(e) = env.step(actions, &mut out) {
                failure.get_or_insert(e);
            }
            k = (k + 1) % ACTION_POOL_STEPS;
        }
    });
    if let Some(e) = failure {
        return Err(e.into());
    }
    // Keep the outputs observable so the work cannot be optimised away.
    std::hint::black_box(&out);
    let steps = (m.calls * (block * num_envs) as u64) as f64;
    let wall = steps / m.wall_s;
    Ok(Rate {
        wall,
        cpu: m.cpu_s.map_or(wall, |c| steps / c),
    })
}

/// One table row: scenario, batched rate, single-env rate.
type Row = (&'static str, Rate, Rate);

/// Measures every scenario; returns the JSON report and the table rows.
fn measure_all(
    args: &EnvsArgs,
) -> anyhow::Result<(serde_json::Map<String, serde_json::Value>, Vec<Row>)> {
    ensure!(
        args.envs >= 1,
        "--envs must be at least 1, got {}",
        args.envs
    );
    ensure!(
        args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 600.0,
        "--seconds must be in (0, 600], got {}",
        args.seconds
    );
    let mut report = serde_json::Map::new();
    report.insert("num_envs".into(), args.envs.into());
    report.insert("seconds_per_measurement".into(), args.seconds.into());
    report.insert("threads".into(), 1.into());
    let mut rows = Vec::new();
    for (scenario, key) in SCENARIOS {
        let batched = measure(scenario, args.envs, args.seconds, args.seed)
            .with_context(|| format!("benchmarking {scenario} with {} envs", args.envs))?;
        let single = measure(scenario, 1, args.seconds, args.seed)
            .with_context(|| format!("benchmarking {scenario} with 1 env"))?;
        report.insert(format!("{key}_steps_per_s"), batched.wall.round().into());
        report.insert(format!("{key}_b1_steps_per_s"), single.wall.round().into());
        report.insert(format!("{key}_steps_per_cpu_s"), batched.cpu.round().into());
        report.insert(
            format!("{key}_b1_steps_per_cpu_s"),
            single.cpu.round().into(),
        );
        rows.push((scenario, batched, single));
    }
    Ok((report, rows))
}

/// Runs `pegmarl bench envs`.
pub fn run(args: EnvsArgs) -> anyhow::Result<()> {
    let (report, rows) = measure_all(&args)?;
    if args.json {
        println!("{}", serde_json::Value::Object(report));
    } else {
        println!(
            "{:<16} {:>24} {:>24} {:>18} {:>18}",
            "scenario",
            format!("{} envs (steps/wall-s)", args.envs),
            format!("{} envs (steps/cpu-s)", args.envs),
            "1 env (wall)",
            "1 env (cpu)"
        );
        for (scenario, batched, single) in rows {
            println!(
                "{scenario:<16} {:>24.0} {:>24.0} {:>18.0} {:>18.0}",
                batched.wall, batched.cpu, single.wall, single.cpu
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_has_every_documented_key_with_positive_rates() {
        let args = EnvsArgs {
            json: true,
            envs: 4,
            seconds: 0.01,
            seed: 0,
        };
        let (report, rows) = measure_all(&args).unwrap();
        assert_eq!(rows.len(), 4);
        for key in [
            "lava_4_steps_per_cpu_s",
            "coopnav_wall_b1_steps_per_cpu_s",
            "lava_4_steps_per_s",
            "door_hard_steps_per_s",
            "coopnav_wall_steps_per_s",
            "lava_4_b1_steps_per_s",
            "door_hard_b1_steps_per_s",
            "coopnav_wall_b1_steps_per_s",
            "smax_5m_vs_6m_steps_per_s",
            "smax_5m_vs_6m_b1_steps_per_s",
        ] {
            let v = report[key].as_f64().unwrap();
            assert!(v > 0.0, "{key} = {v}");
        }
        let bad = EnvsArgs { envs: 0, ..args };
        assert!(measure_all(&bad).is_err());
    }
}

//! `pegmarl bench envs`: env steps per second of lava-4, door-hard and coopnav-wall with
//! random actions, for a batch of envs and for a single env, on the calling thread.
//!
//! An "env step" is one step of one env (all its agents move). Random actions are drawn before
//! the clock starts (a pool of 64 joint actions per env, cycled) so the figure measures the
//! environments, not the action sampler.
//!
//! Two clocks: `<scenario>_steps_per_s` divides by the measuring thread's CPU time (what the
//! code costs on one core, whatever else the machine runs), `<scenario>_wall_steps_per_s` by
//! wall-clock time (what this run got, which on a shared machine includes waiting for a core).
//! On an otherwise idle core the two agree.

use anyhow::{Context, ensure};
use clap::Args;
use pegmarl_core::env::make_vec_env;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::time::{Duration, Instant};

/// Scenarios measured, with the JSON key prefix of each.
const SCENARIOS: [(&str, &str); 3] = [
    ("lava-4", "lava_4"),
    ("door-hard", "door_hard"),
    ("coopnav-wall", "coopnav_wall"),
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

/// CPU time consumed so far by the calling thread.
#[cfg(target_os = "linux")]
fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is always supported on
    // Linux, and the call writes nothing else.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return Duration::ZERO;
    }
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Without a thread CPU clock, CPU time is not measured (the report then uses wall time).
#[cfg(not(target_os = "linux"))]
fn thread_cpu_time() -> Duration {
    Duration::ZERO
}

/// One measurement: env steps per second of thread CPU time and of wall time.
#[derive(Debug, Clone, Copy)]
struct Rate {
    cpu: f64,
    wall: f64,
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
    // Check the clock every `block` steps so a single env is not dominated by reading it.
    let block = (65_536 / num_envs).max(1);
    let mut k = 0usize;
    let mut run_for = |duration: Duration| -> anyhow::Result<(u64, Duration, Duration)> {
        let start = Instant::now();
        let cpu_start = thread_cpu_time();
        let mut steps = 0u64;
        loop {
            for _ in 0..block {
                let actions = &pool[k * per_step..(k + 1) * per_step];
                env.step(actions, &mut out)?;
                k = (k + 1) % ACTION_POOL_STEPS;
            }
            steps += (block * num_envs) as u64;
            let elapsed = start.elapsed();
            if elapsed >= duration {
                return Ok((steps, elapsed, thread_cpu_time().saturating_sub(cpu_start)));
            }
        }
    };
    run_for(Duration::from_secs_f64(seconds / 10.0))?;
    let (steps, wall, cpu) = run_for(Duration::from_secs_f64(seconds))?;
    // Keep the outputs observable so the work cannot be optimised away.
    std::hint::black_box(&out);
    let wall = steps as f64 / wall.as_secs_f64();
    let cpu = if cpu.is_zero() {
        wall
    } else {
        steps as f64 / cpu.as_secs_f64()
    };
    Ok(Rate { cpu, wall })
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
        report.insert(format!("{key}_steps_per_s"), batched.cpu.round().into());
        report.insert(format!("{key}_b1_steps_per_s"), single.cpu.round().into());
        report.insert(
            format!("{key}_wall_steps_per_s"),
            batched.wall.round().into(),
        );
        report.insert(
            format!("{key}_b1_wall_steps_per_s"),
            single.wall.round().into(),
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
            "{:<14} {:>24} {:>24} {:>18} {:>18}",
            "scenario",
            format!("{} envs (steps/cpu-s)", args.envs),
            format!("{} envs (steps/wall-s)", args.envs),
            "1 env (cpu)",
            "1 env (wall)"
        );
        for (scenario, batched, single) in rows {
            println!(
                "{scenario:<14} {:>24.0} {:>24.0} {:>18.0} {:>18.0}",
                batched.cpu, batched.wall, single.cpu, single.wall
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
        assert_eq!(rows.len(), 3);
        for key in [
            "lava_4_wall_steps_per_s",
            "coopnav_wall_b1_wall_steps_per_s",
            "lava_4_steps_per_s",
            "door_hard_steps_per_s",
            "coopnav_wall_steps_per_s",
            "lava_4_b1_steps_per_s",
            "door_hard_b1_steps_per_s",
            "coopnav_wall_b1_steps_per_s",
        ] {
            let v = report[key].as_f64().unwrap();
            assert!(v > 0.0, "{key} = {v}");
        }
        let bad = EnvsArgs { envs: 0, ..args };
        assert!(measure_all(&bad).is_err());
    }
}

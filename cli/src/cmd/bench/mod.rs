//! `pegmarl bench`: throughput measurements, one subcommand per component.
//!
//! With `--json` every subcommand prints exactly one JSON object on stdout (numbers only), so runs
//! can be recorded and compared; without it, a human-readable table.

pub mod discriminator;
pub mod envs;
pub mod learn;
pub mod nn;
pub mod train;
pub mod transport;

use clap::Subcommand;
use std::time::{Duration, Instant};

/// Subcommands of `pegmarl bench`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Networks: MLP forward/backward for the policy and discriminator shapes, tanh, Adam.
    Nn(nn::NnArgs),
    /// Environment steps per second (random actions, batched and single env, one thread).
    Envs(envs::EnvsArgs),
    /// Transport: one lava-4 trajectory chunk through iceoryx2 (publish, receive, validate).
    Transport(transport::TransportArgs),
    /// A real short training run (service, learner, actor processes) end to end: env steps/s,
    /// the per-iteration time breakdown, and one of its chunks over iceoryx2 vs gRPC.
    Train(train::TrainBenchArgs),
    /// The discriminator gRPC service over loopback: ShapedReward/Update throughput and
    /// small-request latency under 1, 16 and 64 concurrent clients.
    Discriminator(discriminator::DiscriminatorArgs),
    /// Time to solve: per seed a real `pegmarl train` until the 10-iteration moving averages
    /// reach 0.9 × the oracle return and 90 % success (docs/RESULTS.md's bar); the wall-clock
    /// seconds and env steps to it per seed and their medians.
    Learn(learn::LearnBenchArgs),
}

/// Runs a `pegmarl bench` subcommand.
pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Nn(args) => nn::run(&args),
        BenchCommand::Envs(args) => envs::run(args),
        BenchCommand::Transport(args) => transport::run(&args),
        BenchCommand::Discriminator(args) => discriminator::run(&args),
        BenchCommand::Train(args) => train::run(&args),
        BenchCommand::Learn(args) => learn::run(&args),
    }
}

/// Longest measurement accepted from `--seconds` (longer runs belong in a profiler).
const MAX_SECONDS: f64 = 600.0;

/// Validates a `--seconds` value: finite, positive and at most [`MAX_SECONDS`].
pub fn parse_seconds(raw: &str) -> Result<f64, String> {
    let seconds: f64 = raw.parse().map_err(|_| format!("not a number: {raw:?}"))?;
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= MAX_SECONDS) {
        return Err(format!("must be in (0, {MAX_SECONDS}], got {seconds}"));
    }
    Ok(seconds)
}

/// A figure for the table: whole numbers from 1000 up and counts without decimals, three
/// decimals otherwise (latencies in ms, seconds per iteration).
fn table_number(value: f64) -> String {
    if value.abs() >= 1000.0 || value.fract() == 0.0 {
        format!("{value:.0}")
    } else {
        format!("{value:.3}")
    }
}

/// The middle of `values` (the upper middle of an even count); NaN when empty. Sorts `values`.
pub fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied().unwrap_or(f64::NAN)
}

/// One timed measurement.
#[derive(Debug, Clone, Copy)]
pub struct Measurement {
    /// Calls of the measured step.
    pub calls: u64,
    /// Wall-clock seconds they took.
    pub wall_s: f64,
    /// Seconds this thread actually ran on a CPU meanwhile (Linux only): on a shared machine the
    /// wall-clock rate includes time spent waiting for a core, this one does not.
    pub cpu_s: Option<f64>,
}

/// Seconds this thread has run on a CPU, from `/proc/thread-self/schedstat` (nanosecond
/// resolution); `None` where that file is unavailable or unreadable.
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    // Kernels without schedstats report 0 here.
    (ns > 0).then_some(ns as f64 * 1e-9)
}

/// Calls `step` once to warm caches and buffers, then repeatedly until `seconds` of wall-clock
/// time have passed.
pub fn measure(seconds: f64, mut step: impl FnMut()) -> Measurement {
    step();
    let budget = Duration::from_secs_f64(seconds);
    let cpu_start = thread_cpu_seconds();
    let start = Instant::now();
    let mut calls = 0;
    loop {
        step();
        calls += 1;
        let elapsed = start.elapsed();
        if elapsed >= budget {
            let cpu_s = cpu_start
                .zip(thread_cpu_seconds())
                .map(|(a, b)| b - a)
                .filter(|&d| d > 0.0);
            return Measurement {
                calls,
                wall_s: elapsed.as_secs_f64(),
                cpu_s,
            };
        }
    }
}

/// Prints named figures as one JSON object (`json`) or as an aligned two-column table.
pub fn report(figures: &[(String, f64)], json: bool) -> anyhow::Result<()> {
    if json {
        let object: serde_json::Map<String, serde_json::Value> = figures
            .iter()
            .map(|(name, value)| (name.clone(), serde_json::json!(value)))
            .collect();
        println!("{}", serde_json::to_string(&object)?);
    } else {
        let width = figures.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
        for (name, value) in figures {
            println!("{name:<width$}  {:>16}", table_number(*value));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_keeps_small_figures_readable() {
        assert_eq!(table_number(2_345_678.4), "2345678");
        assert_eq!(table_number(1.23456), "1.235");
        assert_eq!(table_number(5.0), "5");
        assert_eq!(table_number(0.000_4), "0.000");
        assert_eq!(table_number(f64::NAN), "NaN");
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        // The upper middle of an even count.
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 3.0);
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn seconds_must_be_positive_finite_and_bounded() {
        assert_eq!(parse_seconds("0.5"), Ok(0.5));
        for bad in ["0", "-1", "nan", "inf", "1e9", "abc"] {
            assert!(parse_seconds(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn measure_runs_at_least_once_after_warm_up() {
        let mut count = 0;
        let m = measure(1e-3, || count += 1);
        assert!(m.calls >= 1 && m.wall_s >= 1e-3);
        assert_eq!(count as u64, m.calls + 1);
        if let Some(cpu) = m.cpu_s {
            // A busy loop cannot run longer on a CPU than on the wall clock (plus clock slack).
            assert!(
                cpu > 0.0 && cpu <= m.wall_s + 1e-2,
                "cpu {cpu} wall {}",
                m.wall_s
            );
        }
    }
}

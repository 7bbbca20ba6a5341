//! Request counters per RPC (requests, rows, rejects, latency), logged as one structured line per
//! RPC and interval.
//!
//! Counters are lock-free atomics updated once per request; the reporter swaps the interval
//! counters to zero when it logs, and the totals keep growing for the life of the process.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The RPCs the service counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rpc {
    /// `Info`.
    Info,
    /// `Update`.
    Update,
    /// `ShapedReward`.
    ShapedReward,
    /// `UpdateAndShape`.
    UpdateAndShape,
    /// One message of `ShapedRewardStream`.
    ShapedRewardStream,
    /// `LoadDemonstrations`.
    LoadDemonstrations,
    /// `Checkpoint`.
    Checkpoint,
}

impl Rpc {
    /// Every RPC, in the order of the service definition.
    pub const ALL: [Rpc; 7] = [
        Rpc::Info,
        Rpc::Update,
        Rpc::ShapedReward,
        Rpc::UpdateAndShape,
        Rpc::ShapedRewardStream,
        Rpc::LoadDemonstrations,
        Rpc::Checkpoint,
    ];

    /// The RPC's name in the proto.
    pub fn name(self) -> &'static str {
        match self {
            Rpc::Info => "Info",
            Rpc::Update => "Update",
            Rpc::ShapedReward => "ShapedReward",
            Rpc::UpdateAndShape => "UpdateAndShape",
            Rpc::ShapedRewardStream => "ShapedRewardStream",
            Rpc::LoadDemonstrations => "LoadDemonstrations",
            Rpc::Checkpoint => "Checkpoint",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

#[derive(Debug, Default)]
struct Counters {
    requests: AtomicU64,
    rows: AtomicU64,
    rejects: AtomicU64,
    latency_us_sum: AtomicU64,
    latency_us_max: AtomicU64,
}

/// A snapshot of one RPC's counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RpcCounts {
    /// Requests answered (successfully or not).
    pub requests: u64,
    /// Rows in the successful requests.
    pub rows: u64,
    /// Requests rejected with an error status.
    pub rejects: u64,
    /// Sum of the request latencies, in microseconds.
    pub latency_us_sum: u64,
    /// Largest request latency, in microseconds.
    pub latency_us_max: u64,
}

/// Counters of every RPC: one set since the last report and one since the start.
#[derive(Debug)]
pub struct Metrics {
    interval: [Counters; Rpc::ALL.len()],
    total: [Counters; Rpc::ALL.len()],
    /// When the counters were created; the interval start is kept relative to it.
    created: Instant,
    /// Nanoseconds from `created` to the start of the current interval.
    interval_start_ns: AtomicU64,
}

impl Default for Metrics {
    fn default() -> Self {
        Self {
            interval: Default::default(),
            total: Default::default(),
            created: Instant::now(),
            interval_start_ns: AtomicU64::new(0),
        }
    }
}

impl Metrics {
    /// Counts one answered request.
    pub fn record(&self, rpc: Rpc, rows: usize, ok: bool, latency: Duration) {
        let us = latency.as_micros().min(u128::from(u64::MAX)) as u64;
        for c in [&self.interval[rpc.index()], &self.total[rpc.index()]] {
            c.requests.fetch_add(1, Ordering::Relaxed);
            if ok {
                c.rows.fetch_add(rows as u64, Ordering::Relaxed);
            } else {
                c.rejects.fetch_add(1, Ordering::Relaxed);
            }
            c.latency_us_sum.fetch_add(us, Ordering::Relaxed);
            c.latency_us_max.fetch_max(us, Ordering::Relaxed);
        }
    }

    /// Starts timing a request; see [`RequestTimer::finish`].
    pub fn start(&self, rpc: Rpc) -> RequestTimer<'_> {
        RequestTimer {
            metrics: self,
            rpc,
            start: Instant::now(),
        }
    }

    /// Counts since the start of the process.
    pub fn totals(&self, rpc: Rpc) -> RpcCounts {
        let c = &self.total[rpc.index()];
        RpcCounts {
            requests: c.requests.load(Ordering::Relaxed),
            rows: c.rows.load(Ordering::Relaxed),
            rejects: c.rejects.load(Ordering::Relaxed),
            latency_us_sum: c.latency_us_sum.load(Ordering::Relaxed),
            latency_us_max: c.latency_us_max.load(Ordering::Relaxed),
        }
    }

    /// Takes (and resets) the counts since the previous call.
    pub fn take_interval(&self, rpc: Rpc) -> RpcCounts {
        let c = &self.interval[rpc.index()];
        RpcCounts {
            requests: c.requests.swap(0, Ordering::Relaxed),
            rows: c.rows.swap(0, Ordering::Relaxed),
            rejects: c.rejects.swap(0, Ordering::Relaxed),
            latency_us_sum: c.latency_us_sum.swap(0, Ordering::Relaxed),
            latency_us_max: c.latency_us_max.swap(0, Ordering::Relaxed),
        }
    }

    /// Ends the current interval: the time since the previous call (or since creation).
    fn take_interval_duration(&self) -> Duration {
        let now = self.created.elapsed().as_nanos().min(u128::from(u64::MAX)) as u64;
        let start = self.interval_start_ns.swap(now, Ordering::Relaxed);
        Duration::from_nanos(now.saturating_sub(start))
    }

    /// Logs one line per RPC that saw requests since the last report, with rates over the time
    /// that actually passed (the last report at shutdown covers less than a full interval).
    pub fn log_interval(&self) {
        let interval = self.take_interval_duration();
        for rpc in Rpc::ALL {
            let c = self.take_interval(rpc);
            if c.requests == 0 {
                continue;
            }
            let secs = interval.as_secs_f64().max(1e-9);
            tracing::info!(
                rpc = rpc.name(),
                requests = c.requests,
                rows = c.rows,
                rejects = c.rejects,
                rows_per_s = c.rows as f64 / secs,
                mean_latency_ms = c.latency_us_sum as f64 / c.requests as f64 / 1e3,
                max_latency_ms = c.latency_us_max as f64 / 1e3,
                interval_s = interval.as_secs_f64(),
                "rpc metrics"
            );
        }
    }

    /// Logs [`Metrics::log_interval`] every `every` until `shutdown` resolves.
    pub async fn report_every(&self, every: Duration, shutdown: impl Future<Output = ()>) {
        let mut ticker = tokio::time::interval(every);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        ticker.tick().await;
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                _ = ticker.tick() => self.log_interval(),
                () = &mut shutdown => return,
            }
        }
    }
}

/// Measures one request's latency; dropped without [`RequestTimer::finish`] it counts nothing.
#[derive(Debug)]
pub struct RequestTimer<'a> {
    metrics: &'a Metrics,
    rpc: Rpc,
    start: Instant,
}

impl RequestTimer<'_> {
    /// Counts the request with its rows and outcome.
    pub fn finish(self, rows: usize, ok: bool) {
        self.metrics
            .record(self.rpc, rows, ok, self.start.elapsed());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_requests_rows_rejects_and_latency() {
        let m = Metrics::default();
        m.record(Rpc::ShapedReward, 16, true, Duration::from_micros(100));
        m.record(Rpc::ShapedReward, 16, false, Duration::from_micros(300));
        m.record(Rpc::Update, 8, true, Duration::from_micros(5));
        let c = m.take_interval(Rpc::ShapedReward);
        assert_eq!(
            c,
            RpcCounts {
                requests: 2,
                rows: 16,
                rejects: 1,
                latency_us_sum: 400,
                latency_us_max: 300
            }
        );
        assert_eq!(m.take_interval(Rpc::ShapedReward), RpcCounts::default());
        assert_eq!(m.totals(Rpc::ShapedReward).requests, 2);
        assert_eq!(m.totals(Rpc::Update).rows, 8);
        assert_eq!(m.totals(Rpc::Info), RpcCounts::default());
    }

    #[test]
    fn intervals_cover_the_time_between_reports() {
        let m = Metrics::default();
        let first = m.take_interval_duration();
        let second = m.take_interval_duration();
        // Consecutive intervals tile the time since creation: none is counted twice.
        assert!(first + second <= m.created.elapsed());
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(2) {
            std::hint::spin_loop();
        }
        assert!(m.take_interval_duration() >= Duration::from_millis(2));
    }
}

//! iceoryx2's own log lines, routed into the process's `tracing` log (target `iceoryx2`).
//!
//! iceoryx2 logs to the console by itself, at INFO and up, and many of its warnings carry the
//! `Debug` form of the port or service they come from: kilobytes per line when a peer dies,
//! about conditions the transport already detects, counts and reports in its own words (a
//! dead actor is an absent one, an undelivered chunk is retried and counted). Routed here,
//! its INFO and WARN lines are `tracing` DEBUG lines, its ERROR and FATAL ones WARN lines, and
//! the origin (that `Debug` form) is only in TRACE lines: `RUST_LOG=iceoryx2=debug` shows
//! iceoryx2's messages, `RUST_LOG=iceoryx2=trace` everything it says.

use iceoryx2_log::{Log, LogLevel};
use std::sync::Once;

/// The logger iceoryx2 is given.
struct ToTracing;

impl Log for ToTracing {
    fn log(&self, level: LogLevel, origin: std::fmt::Arguments, message: std::fmt::Arguments) {
        match level {
            LogLevel::Trace | LogLevel::Debug => {
                tracing::trace!(target: "iceoryx2", origin = %origin, "{message}")
            }
            LogLevel::Info | LogLevel::Warn => tracing::debug!(target: "iceoryx2", "{message}"),
            LogLevel::Error | LogLevel::Fatal => tracing::warn!(target: "iceoryx2", "{message}"),
        }
        if tracing::enabled!(target: "iceoryx2", tracing::Level::TRACE) && level >= LogLevel::Info {
            tracing::trace!(target: "iceoryx2", origin = %origin, "origin of the line above");
        }
    }
}

static TO_TRACING: ToTracing = ToTracing;

/// Routes iceoryx2's log into `tracing` (once per process; before the first iceoryx2 call,
/// which [`super::TransportNode::create`] makes sure of for the project's processes). The
/// level iceoryx2 itself filters at stays INFO, or `IOX2_LOG_LEVEL` when set.
pub fn route_iceoryx2_log() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        iceoryx2_log::set_logger(&TO_TRACING);
        iceoryx2_log::set_log_level_from_env_or(LogLevel::Info);
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// What a `tracing` subscriber at `filter` writes while `f` runs.
    fn captured(filter: &str, f: impl FnOnce()) -> String {
        let buffer = Arc::new(Mutex::new(Vec::new()));
        let sink = buffer.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_ansi(false)
            .with_writer(move || Writer(sink.clone()))
            .finish();
        tracing::subscriber::with_default(subscriber, f);
        String::from_utf8(buffer.lock().unwrap().clone()).unwrap()
    }

    struct Writer(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Writer {
        fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(bytes);
            Ok(bytes.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_warning_with_a_huge_origin_is_one_short_debug_line() {
        let origin = "Subscriber { details: ".to_owned() + &"x".repeat(6000) + " }";
        let warn = || {
            TO_TRACING.log(
                LogLevel::Warn,
                format_args!("{origin}"),
                format_args!("connection to a dead publisher removed"),
            )
        };
        // At the default level nothing of it is printed.
        assert_eq!(captured("info", warn), "");
        // At DEBUG the message, without the origin.
        let debug = captured("iceoryx2=debug", warn);
        assert!(
            debug.contains("connection to a dead publisher removed"),
            "{debug}"
        );
        assert!(debug.len() < 300, "{} bytes: {debug}", debug.len());
        // At TRACE the origin too.
        assert!(captured("iceoryx2=trace", warn).contains(&origin));
        // iceoryx2's errors stay visible at the default level, still without the origin.
        let error = captured("info", || {
            TO_TRACING.log(
                LogLevel::Error,
                format_args!("{origin}"),
                format_args!("boom"),
            )
        });
        assert!(
            error.contains("WARN") && error.contains("boom") && error.len() < 300,
            "{error}"
        );
    }
}

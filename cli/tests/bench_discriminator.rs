//! `pegmarl bench discriminator` end to end on short measurements: a real server on loopback, a
//! real load generator, one JSON object with every documented figure; in plain text and over
//! TLS.

mod common;

use common::{ok_json_line, pegmarl};

#[test]
fn bench_discriminator_prints_one_json_object_with_every_figure() {
    check_figures(&[], 0.0);
}

#[test]
fn bench_discriminator_over_tls_measures_the_same_figures() {
    check_figures(&["--tls"], 1.0);
}

/// Runs the benchmark briefly with `extra` arguments and checks every figure.
fn check_figures(extra: &[&str], tls: f64) {
    let mut args = vec![
        "bench",
        "discriminator",
        "--json",
        "--seconds",
        "0.2",
        "--trials",
        "3",
        "--trial-seconds",
        "0.1",
        "--server-threads",
        "1",
        "--client-threads",
        "1",
    ];
    args.extend_from_slice(extra);
    let figures = ok_json_line(pegmarl(args));
    let get = |key: &str| {
        figures[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} missing or not a number: {figures}"))
    };
    assert_eq!(get("server_threads"), 1.0);
    assert_eq!(get("client_threads"), 1.0);
    assert_eq!(get("tls"), tls);
    assert_eq!(get("trials"), 3.0);
    for key in [
        "shaped_reward_rows_per_s",
        "update_rows_per_s",
        "small_handler_us",
    ] {
        let v = get(key);
        assert!(v.is_finite() && v > 0.0, "{key} = {v}: {figures}");
    }
    for c in [1, 16, 64] {
        let p50 = get(&format!("small_p50_ms_c{c}"));
        let p99 = get(&format!("small_p99_ms_c{c}"));
        let worst = get(&format!("small_p99_ms_c{c}_worst"));
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= worst, "c{c}: {figures}");
        if let Some(steal) = figures[format!("steal_ms_c{c}")].as_f64() {
            assert!(steal >= 0.0, "c{c}: {figures}");
        }
    }
}

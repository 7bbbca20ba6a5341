//! The two-host check of deploy/netns/check.sh (learner host and actor host as network
//! namespaces joined by a veth pair) against this build's executable. It needs root, so it
//! is ignored by default and runs only with `PEGMARL_NETNS_TEST=1`:
//! `PEGMARL_NETNS_TEST=1 cargo test -p pegmarl --test netns -- --ignored`.

use std::path::Path;
use std::process::Command;

#[test]
#[ignore = "needs root and ip netns; run with PEGMARL_NETNS_TEST=1 and --ignored"]
fn learner_and_actor_on_two_network_namespaces() {
    check("0");
}

#[test]
#[ignore = "needs root and ip netns; run with PEGMARL_NETNS_TEST=1 and --ignored"]
fn learner_and_actor_on_two_network_namespaces_over_tls() {
    check("1");
}

/// Runs the script with `PEGMARL_NETNS_TLS=tls`.
fn check(tls: &str) {
    if std::env::var_os("PEGMARL_NETNS_TEST").as_deref() != Some("1".as_ref()) {
        eprintln!("skipped: set PEGMARL_NETNS_TEST=1 (as root) to run the network namespace check");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/netns/check.sh");
    let out = Command::new("bash")
        .arg(&script)
        .arg(env!("CARGO_BIN_EXE_pegmarl"))
        .env("PEGMARL_NETNS_TLS", tls)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{} exited with {}\n{stdout}\n{}",
        script.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.starts_with("netns check ok:"), "{stdout}");
    let route = if tls == "1" {
        "grpc (tls)"
    } else {
        "grpc (plain)"
    };
    assert!(stdout.contains(route), "{stdout}");
}

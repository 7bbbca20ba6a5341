//! The real `pegmarl-discriminator` process: it prints its bound address, answers over gRPC,
//! writes a checkpoint on SIGTERM and restores it on the next start.

use crate::support::{bits, shaped_request, update_request};
use pb::discriminator_service_client::DiscriminatorServiceClient;
use pegmarl_proto::discriminator::v1 as pb;
use std::process::Stdio;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader};

struct Process {
    child: tokio::process::Child,
    addr: String,
}

async fn start(checkpoint_dir: &std::path::Path) -> Process {
    spawn_printing(&["--checkpoint-dir".as_ref(), checkpoint_dir.as_os_str()]).await
}

/// The service on a free loopback port with lava-2 BFS demos and `extra` arguments, once it
/// has printed its address.
async fn spawn_printing(extra: &[&std::ffi::OsStr]) -> Process {
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_pegmarl-discriminator"))
        .args([
            "--bfs-demos",
            "lava-2",
            "--bfs-episodes",
            "3",
            "--bind",
            "127.0.0.1:0",
            "--print-addr",
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    // The address line arrives once the listener is bound; the timeout only bounds a broken start.
    let line = tokio::time::timeout(
        Duration::from_secs(60),
        BufReader::new(stdout).lines().next_line(),
    )
    .await
    .expect("the service printed no address within 60 s")
    .unwrap()
    .expect("the service exited before printing its address");
    Process { child, addr: line }
}

async fn client(addr: &str) -> DiscriminatorServiceClient<tonic::transport::Channel> {
    DiscriminatorServiceClient::connect(format!("http://{addr}"))
        .await
        .unwrap()
}

async fn terminate(mut p: Process) {
    let pid = p.child.id().unwrap().to_string();
    let sent = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    assert!(sent.success());
    let status = tokio::time::timeout(Duration::from_secs(60), p.child.wait())
        .await
        .expect("the service did not stop within 60 s of SIGTERM")
        .unwrap();
    assert!(status.success(), "exit status {status}");
}

#[tokio::test]
async fn sigterm_checkpoints_and_the_next_start_restores_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = start(dir.path()).await;
    assert!(p.addr.starts_with("127.0.0.1:"), "{}", p.addr);
    let mut c = client(&p.addr).await;
    let u = c.update(update_request(256, 1)).await.unwrap().into_inner();
    assert_eq!(u.model_version, 1);
    let query = shaped_request(0, 200, 3);
    let before = c.shaped_reward(query.clone()).await.unwrap().into_inner();
    terminate(p).await;
    assert!(dir.path().join("discriminator.ckpt").is_file());

    let p = start(dir.path()).await;
    let mut c = client(&p.addr).await;
    let info = c.info(pb::InfoRequest {}).await.unwrap().into_inner();
    assert_eq!((info.model_version, info.iteration), (1, 1));
    let after = c.shaped_reward(query).await.unwrap().into_inner();
    assert_eq!(after.model_version, 1);
    assert_eq!(bits(&after), bits(&before));
    terminate(p).await;
}

#[tokio::test]
async fn unusable_tls_files_fail_the_start_naming_field_and_file_before_any_address() {
    let dir = tempfile::tempdir().unwrap();
    let pair = pegmarl_proto::tls::self_signed(&["127.0.0.1".to_owned()]).unwrap();
    let cert = dir.path().join("cert.pem");
    std::fs::write(&cert, &pair.cert_pem).unwrap();
    let missing_key = dir.path().join("missing.key");
    let out = tokio::process::Command::new(env!("CARGO_BIN_EXE_pegmarl-discriminator"))
        .args([
            "--bfs-demos",
            "lava-2",
            "--bind",
            "127.0.0.1:0",
            "--print-addr",
        ])
        .arg("--tls-cert")
        .arg(&cert)
        .arg("--tls-key")
        .arg(&missing_key)
        .output()
        .await
        .unwrap();
    assert!(!out.status.success());
    assert!(out.stdout.is_empty(), "no address was announced");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("service.tls.key") && stderr.contains("missing.key"),
        "{stderr}"
    );
}

#[tokio::test]
async fn the_address_file_holds_the_printed_address_once_it_is_printed() {
    let dir = tempfile::tempdir().unwrap();
    let addr_file = dir.path().join("addr");
    let p = spawn_printing(&["--addr-file".as_ref(), addr_file.as_os_str()]).await;
    // The file is written before the line is printed.
    assert_eq!(
        std::fs::read_to_string(&addr_file).unwrap(),
        format!("{}\n", p.addr)
    );
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        names,
        vec![std::ffi::OsString::from("addr")],
        "no temporary left"
    );
    terminate(p).await;
}

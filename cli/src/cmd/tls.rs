//! `pegmarl tls`: certificates for the gRPC endpoints' TLS (`[service.tls]`,
//! `[transport.grpc_tls]`).

use anyhow::{Context, ensure};
use clap::Subcommand;
use pegmarl_core::atomic_file::{write_atomic, write_atomic_private};
use std::path::{Path, PathBuf};

/// Subcommands of `pegmarl tls`.
#[derive(Debug, Subcommand)]
pub enum TlsCommand {
    /// Write a new self-signed certificate (`<out>/cert.pem`) and its private key
    /// (`<out>/key.pem`, readable by its owner only), for a run on hosts you control: point the
    /// section's `cert` and `key` at them on the server, and `ca` at `cert.pem` on other hosts.
    /// For anything public use certificates of your own CA.
    SelfSigned {
        /// A DNS name or IP address clients will dial (repeat for several); the certificate is
        /// valid for exactly these. Default: `localhost` and `127.0.0.1`.
        #[arg(long = "name")]
        names: Vec<String>,
        /// Directory to write into (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Replace `cert.pem` and `key.pem` if they exist.
        #[arg(long)]
        force: bool,
    },
}

/// `dir/cert.pem` and `dir/key.pem` of a new self-signed certificate for `names`, the key
/// readable by its owner only; `dir` must exist. Returns the two paths.
pub fn write_self_signed(dir: &Path, names: &[String]) -> anyhow::Result<(PathBuf, PathBuf)> {
    let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
    let pair = pegmarl_proto::tls::self_signed(names)
        .with_context(|| format!("--name {}", names.join(" --name ")))?;
    write_atomic_private(&key, pair.key_pem.as_bytes())?;
    write_atomic(&cert, pair.cert_pem.as_bytes())?;
    Ok((cert, key))
}

/// Runs a `pegmarl tls` subcommand.
pub fn run(command: TlsCommand) -> anyhow::Result<()> {
    match command {
        TlsCommand::SelfSigned { names, out, force } => {
            let names = if names.is_empty() {
                vec!["localhost".to_owned(), "127.0.0.1".to_owned()]
            } else {
                names
            };
            for name in ["cert.pem", "key.pem"] {
                let path = out.join(name);
                ensure!(
                    force || !path.exists(),
                    "{} exists; pass --force to replace it",
                    path.display()
                );
            }
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let (cert, key) = write_self_signed(&out, &names)?;
            println!(
                "{}",
                serde_json::json!({
                    "cert": cert.display().to_string(),
                    "key": key.display().to_string(),
                    "names": names,
                })
            );
            Ok(())
        }
    }
}

//! Detects whether the compiler supports AVX-512 target features (stable since Rust 1.89, above
//! the workspace's minimum of 1.85) and, if so, sets `cfg(pegmarl_avx512)` so the network kernels
//! also get an AVX-512 variant. Older compilers build the SSE2/AVX2 variants only.

use std::process::Command;

/// First Rust release whose stable compiler accepts `#[target_feature(enable = "avx512f")]`.
const AVX512_MINOR: u32 = 89;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(pegmarl_avx512)");
    println!("cargo::rerun-if-env-changed=RUSTC");
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".to_string());
    let version = Command::new(rustc)
        .arg("--version")
        .output()
        .ok()
        .and_then(|out| String::from_utf8(out.stdout).ok());
    // "rustc 1.95.0 (59807616e 2026-04-14)" -> (1, 95)
    let minor = version.as_deref().and_then(|v| {
        let mut parts = v.split_whitespace().nth(1)?.split('.');
        let major: u32 = parts.next()?.parse().ok()?;
        let minor: u32 = parts.next()?.parse().ok()?;
        (major == 1).then_some(minor)
    });
    if minor.is_some_and(|m| m >= AVX512_MINOR) {
        println!("cargo::rustc-cfg=pegmarl_avx512");
    }
}

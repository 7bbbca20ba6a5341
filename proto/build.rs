//! Compiles `proto/**/*.proto` with `tonic-prost-build`, using the `protoc` shipped by
//! `protoc-bin-vendored` so that a fresh machine needs no system package.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protoc = protoc_bin_vendored::protoc_bin_path()?;
    // SAFETY: build scripts are single-threaded; nothing else reads the environment concurrently.
    unsafe { std::env::set_var("PROTOC", protoc) };
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let protos = [
        "proto/pegmarl/discriminator/v1/discriminator.proto",
        "proto/pegmarl/learner/v1/ingest.proto",
    ];
    tonic_prost_build::configure()
        .file_descriptor_set_path(out_dir.join("pegmarl_descriptor.bin"))
        // Chunks and weights are large byte strings: `Bytes` lets the learner share one encoded
        // weight vector among all subscribers and decode a chunk without an extra copy.
        .bytes(".pegmarl.learner.v1")
        // Undecodable messages are the sender's fault: INVALID_ARGUMENT, not prost's INTERNAL.
        .codec_path("crate::codec::PegmarlCodec")
        .compile_protos(&protos, &["proto"])?;
    for p in protos {
        println!("cargo:rerun-if-changed={p}");
    }
    Ok(())
}

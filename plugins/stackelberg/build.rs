//! Compiles schemas/stackelberg.proto (the `/game` trace) with prost, using protox so no system
//! `protoc` is needed, and writes the FileDescriptorSet the plugin hands to the host as the
//! trace channel's schema. The same recipe as engine/build.rs uses for schemas/laneplay.proto.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let schemas = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../schemas");
    let proto = schemas.join("stackelberg.proto");
    println!("cargo:rerun-if-changed={}", proto.display());
    let fds = protox::compile([&proto], [&schemas])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("stackelberg_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}

//! Compiles schemas/*.proto with prost, using protox so no system `protoc` is needed, and
//! writes the FileDescriptorSet that every MCAP channel carries as its schema data; compiles
//! the few lines of C behind FMI 2.0's logger.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let schemas = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../schemas");
    let proto = schemas.join("laneplay.proto");
    println!("cargo:rerun-if-changed={}", proto.display());
    let fds = protox::compile([&proto], [&schemas])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("laneplay_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    prost_build::Config::new().compile_fds(fds)?;
    // FMI 2.0's logger is variadic, which stable Rust cannot define (engine/src/fmi/fmi2.rs).
    println!("cargo:rerun-if-changed=src/fmi/fmi2_logger.c");
    cc::Build::new()
        .file("src/fmi/fmi2_logger.c")
        .warnings(false)
        .try_compile("laneplay_fmi2_logger")?;
    Ok(())
}

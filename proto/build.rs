//! Generates the gRPC code with protox (a pure-Rust protobuf compiler), so
//! building needs no system `protoc`, and writes the encoded descriptor set
//! used by server reflection.
use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto = "proto/granflux/v1/granflux.proto";
    println!("cargo:rerun-if-changed={proto}");
    let fds = protox::compile([proto], ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("granflux_descriptor.bin"), fds.encode_to_vec())?;
    // Undecodable input is the sender's fault: INVALID_ARGUMENT (src/codec.rs).
    tonic_prost_build::configure().codec_path("crate::codec::GranfluxCodec").compile_fds(fds)?;
    Ok(())
}

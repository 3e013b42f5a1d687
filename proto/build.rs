//! Compiles `battery/v1/*.proto` (with Debian's protoc): the messages always, the client
//! and server stubs with the `client` and `server` features; keeps the descriptor set for
//! server reflection.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    let feature = |name: &str| std::env::var_os(format!("CARGO_FEATURE_{name}")).is_some();
    tonic_build::configure()
        .build_client(feature("CLIENT"))
        .build_server(feature("SERVER"))
        .file_descriptor_set_path(out.join("battery_v1_descriptor.bin"))
        .compile_protos(&["battery/v1/plant.proto"], &["."])?;
    println!("cargo:rerun-if-changed=battery/v1/plant.proto");
    Ok(())
}

//! Compiles `battery/v1/*.proto` (with Debian's protoc) and keeps the descriptor set for
//! server reflection.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_build::configure()
        .file_descriptor_set_path(out.join("battery_v1_descriptor.bin"))
        .compile_protos(&["battery/v1/plant.proto"], &["."])?;
    println!("cargo:rerun-if-changed=battery/v1/plant.proto");
    Ok(())
}

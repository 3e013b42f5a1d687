//! The `battery.v1` protocol: prost messages and tonic client/server for `PlantService`.
//!
//! The `.proto` files under `proto/battery/v1/` are the single source; this crate only
//! compiles them.

/// Messages and services of package `battery.v1`.
pub mod v1 {
    #![allow(missing_docs, clippy::all)]
    tonic::include_proto!("battery.v1");

    /// Encoded `FileDescriptorSet` of the protocol, for gRPC server reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        tonic::include_file_descriptor_set!("battery_v1_descriptor");
}

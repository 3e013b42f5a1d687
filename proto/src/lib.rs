//! The `battery.v1` protocol: prost messages; with the `client` feature the `PlantService`
//! client and the client side of the transport, with `server` the service trait.
//!
//! The `.proto` files under `proto/battery/v1/` are the single source; this crate only
//! compiles them.

/// Messages and services of package `battery.v1`.
pub mod v1 {
    #![allow(missing_docs, clippy::all)]
    include!(concat!(env!("OUT_DIR"), "/battery.v1.rs"));

    /// Encoded `FileDescriptorSet` of the protocol, for gRPC server reflection.
    #[cfg(feature = "server")]
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        include_bytes!(concat!(env!("OUT_DIR"), "/battery_v1_descriptor.bin"));
}

#[cfg(feature = "client")]
pub mod credentials;
#[cfg(feature = "client")]
pub mod transport;

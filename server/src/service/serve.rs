//! Running the service: tonic server, TLS, tokens, health, reflection, idle reaping,
//! graceful shutdown.

use super::auth::Auth;
use super::registry::{Limits, Registry};
use super::spin::Spin;
use super::PlantServer;
use crate::listener::Listener;
use battery_proto::transport::HTTP2_WINDOW_BYTES;
use battery_proto::v1 as pb;
use pb::plant_service_server::PlantServiceServer;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

/// Who may call and how the connection is protected.
#[derive(Clone)]
pub struct Trust {
    /// Token check of `battery.v1` requests (health and reflection stay open).
    pub auth: Auth,
    /// The server's certificate chain and key for TLS; plaintext without.
    pub tls: Option<tonic::transport::Identity>,
}

impl std::fmt::Debug for Trust {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // tonic's `Identity` would print the private key.
        f.debug_struct("Trust")
            .field("auth", &self.auth)
            .field("tls", &self.tls.is_some())
            .finish()
    }
}

/// Serves `battery.v1` on `listener` until `stop` resolves, then drains and returns.
///
/// Open streams are ended with UNAVAILABLE when `stop` fires, so that draining finishes.
/// With `metrics`, serves the metrics endpoint there too (see [`super::metrics`]); with
/// `spin`, runs the latency mode's task beside it (see [`super::spin`]).
pub async fn serve(
    listener: Listener,
    metrics: Option<tokio::net::TcpListener>,
    limits: Limits,
    trust: Trust,
    spin: Option<Spin>,
    stop: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let registry = Arc::new(Registry::new(limits));
    let (shutdown_tx, shutdown_rx) = watch::channel(false);
    let mut service = PlantServer::new(registry.clone(), shutdown_rx.clone());
    let spin = spin.map(Arc::new);
    if let Some(spin) = &spin {
        service = service.with_spin(spin.clone());
    }
    let spinner = spin.map(|spin| tokio::spawn(async move { spin.run().await }));
    let counters = service.metrics().clone();
    let scrapes = metrics.map(|l| {
        tokio::spawn(super::metrics::serve_metrics(
            l,
            counters.clone(),
            registry.clone(),
            super::until_shutdown(shutdown_rx.clone()),
        ))
    });

    let (mut health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<PlantServiceServer<PlantServer>>()
        .await;
    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;

    let reaper = tokio::spawn(reap_idle(registry.clone(), shutdown_rx.clone()));
    let plant = PlantServiceServer::new(service)
        .max_decoding_message_size(limits.max_message_bytes)
        .max_encoding_message_size(limits.max_message_bytes);
    let plant =
        tonic::service::interceptor::InterceptedService::new(plant, trust.auth.interceptor());

    let addr = listener.local_addr()?;
    tracing::info!(%addr, "battery.v1 plant server listening");
    let drained = shutdown_rx.clone();
    let signal = async move {
        stop.await;
        tracing::info!("shutting down: ending streams and draining connections");
        let _ = shutdown_tx.send(true);
    };
    let mut builder = tonic::transport::Server::builder();
    if let Some(identity) = trust.tls {
        builder =
            builder.tls_config(tonic::transport::ServerTlsConfig::new().identity(identity))?;
    }
    let router = builder
        .initial_stream_window_size(Some(HTTP2_WINDOW_BYTES))
        .initial_connection_window_size(Some(HTTP2_WINDOW_BYTES))
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(super::metrics::CountRefusals::new(plant, counters));
    let server = listener.serve(router, signal);
    tokio::pin!(server);
    // Drain for at most DRAIN_TIMEOUT after the signal; a client that holds a connection
    // open forever must not keep the process alive.
    let result = tokio::select! {
        r = &mut server => r,
        _ = async {
            super::until_shutdown(drained).await;
            tokio::time::sleep(DRAIN_TIMEOUT).await;
        } => {
            tracing::warn!("connections still open after {:?}; closing them", DRAIN_TIMEOUT);
            Ok(())
        }
    };
    reaper.abort();
    scrapes.inspect(|s| s.abort());
    spinner.inspect(|s| s.abort());
    tracing::info!(packs = registry.len(), "server stopped");
    result
}

/// How long shutdown waits for open connections to finish.
pub const DRAIN_TIMEOUT: Duration = Duration::from_secs(5);

async fn reap_idle(registry: Arc<Registry>, shutdown: watch::Receiver<bool>) {
    let stop = super::until_shutdown(shutdown);
    tokio::pin!(stop);
    let period = (registry.limits.idle_timeout / 4)
        .clamp(Duration::from_millis(50), Duration::from_secs(10));
    let mut tick = tokio::time::interval(period);
    loop {
        tokio::select! {
            _ = tick.tick() => {
                for id in registry.reap_idle() {
                    tracing::info!(pack = %id, "pack deleted: idle for longer than {:?}", registry.limits.idle_timeout);
                }
                if registry.is_empty() {
                    release_free_memory();
                }
            }
            _ = &mut stop => return,
        }
    }
}

/// Hands the memory the allocator holds free back to the OS; called at each reaper tick
/// while the server holds no pack. glibc keeps freed memory in its arenas (up to 8 per
/// core, one per thread that allocated under contention) for reuse, and returns only the
/// top of each when it is large: after a burst of packs and connections the process stays
/// some 4-9 MiB above its idle size until this is called (measured in docs/faults.md). A
/// walk of the free lists: microseconds when there is nothing to give back.
fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim takes no pointer; it walks glibc's own free lists under their locks.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Resolves on SIGINT or SIGTERM.
pub async fn termination_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}

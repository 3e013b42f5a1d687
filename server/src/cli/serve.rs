//! `battery-sim serve`: the plant as a gRPC server.

use anyhow::Result;
use battery_sim::service::registry::Limits;
use battery_sim::service::serve;
use battery_sim::transport::{Address, Listener};
use clap::Args;
use std::io::Write;
use std::time::Duration;

/// Flags of `battery-sim serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on: IP:PORT (loopback by default; port 0 picks a free port, printed
    /// at start) or unix:PATH (a Unix socket, removed at exit).
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub addr: Address,
    /// Most cells in one pack.
    #[arg(long, default_value_t = Limits::default().max_cells_per_pack)]
    pub max_cells_per_pack: usize,
    /// Most packs held at once.
    #[arg(long, default_value_t = Limits::default().max_packs)]
    pub max_packs: usize,
    /// Most cells over all packs.
    #[arg(long, default_value_t = Limits::default().max_total_cells)]
    pub max_total_cells: usize,
    /// Largest gRPC message either way, MiB.
    #[arg(long, default_value_t = Limits::default().max_message_bytes >> 20)]
    pub max_message_mib: usize,
    /// Threads that run the network side (rayon's pool steps the cells on every core).
    #[arg(long, default_value_t = 1)]
    pub io_threads: usize,
    /// Delete a pack nobody has used for this long, s.
    #[arg(long, default_value_t = Limits::default().idle_timeout.as_secs_f64())]
    pub idle_timeout_s: f64,
    /// Most work in one step of one pack, in cell sub-steps (cells x ceil(dt / 10 s)); a
    /// pack over it is refused at creation with RESOURCE_EXHAUSTED.
    #[arg(long, default_value_t = Limits::default().max_cell_substeps_per_step)]
    pub max_cell_substeps_per_step: usize,
    /// Serve Prometheus metrics over HTTP at IP:PORT/metrics (port 0 picks a free port,
    /// printed at start as `metrics on IP:PORT`).
    #[arg(long)]
    pub metrics_addr: Option<std::net::SocketAddr>,
}

/// Runs the server until SIGINT or SIGTERM.
pub fn run(a: ServeArgs) -> Result<()> {
    if !(a.idle_timeout_s.is_finite() && a.idle_timeout_s > 0.0) {
        anyhow::bail!("--idle-timeout-s must be > 0");
    }
    let limits = Limits {
        max_cells_per_pack: a.max_cells_per_pack,
        max_packs: a.max_packs,
        max_total_cells: a.max_total_cells,
        max_message_bytes: a.max_message_mib << 20,
        idle_timeout: Duration::from_secs_f64(a.idle_timeout_s),
        max_cell_substeps_per_step: a.max_cell_substeps_per_step,
        ..Limits::default()
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(a.io_threads.max(1))
        .enable_all()
        .build()?;
    let result = runtime.block_on(async {
        let listener = Listener::bind(&a.addr).await?;
        let metrics = match a.metrics_addr {
            Some(addr) => Some(tokio::net::TcpListener::bind(addr).await?),
            None => None,
        };
        // One machine-readable line on stdout, for scripts and tests started with port 0,
        // and the metrics' address on the next, in one write: a reader that stops after
        // the first line must not make a later write fail.
        let mut banner = format!("listening on {}\n", listener.local_addr()?);
        if let Some(m) = &metrics {
            banner += &format!("metrics on {}\n", m.local_addr()?);
        }
        let mut stdout = std::io::stdout().lock();
        stdout.write_all(banner.as_bytes())?;
        stdout.flush()?;
        drop(stdout);
        serve::serve(listener, metrics, limits, serve::termination_signal()).await
    });
    // A step still running on a blocking thread would hold a plain drop of the runtime
    // for as long as it takes (31 s for one 65,536-cell step of an hour): give it 1 s.
    runtime.shutdown_timeout(Duration::from_secs(1));
    result
}

//! `battery-sim serve`: the plant as a gRPC server.

use anyhow::{bail, Context, Result};
use battery_proto::transport::Address;
use battery_sim::listener::Listener;
use battery_sim::service::auth::{Auth, Quota};
use battery_sim::service::registry::Limits;
use battery_sim::service::serve;
use battery_sim::service::spin::Spin;
use clap::Args;
use std::io::Write;
use std::path::PathBuf;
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
    /// Server certificate chain, PEM: serve TLS (with --tls-key; TCP only).
    #[arg(long, requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// Private key of --tls-cert, PEM.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Token file, lines `NAME TOKEN [cells=N] [packs=N]`, readable by its owner only:
    /// battery.v1 requests need `authorization: Bearer TOKEN`, and packs belong to their
    /// token.
    #[arg(long)]
    pub tokens: Option<PathBuf>,
    /// Most cells over one token's packs, unless its line sets cells=N [default:
    /// --max-total-cells].
    #[arg(long)]
    pub quota_cells: Option<usize>,
    /// Most packs of one token, unless its line sets packs=N [default: --max-packs].
    #[arg(long)]
    pub quota_packs: Option<usize>,
    /// Serve without --tokens on an address other than loopback (anyone who reaches it may
    /// use the server).
    #[arg(long)]
    pub insecure: bool,
    /// Latency mode: for this long after each step request, keep a network thread polling
    /// the sockets instead of sleeping, so that the next step of a control loop does not
    /// wait for a core to wake up; at most 1000000. It costs a busy core while steps come
    /// faster than the window. 0: off.
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
}

/// The token check and TLS identity that the flags ask for; refuses an open server off
/// loopback unless --insecure.
fn trust(a: &ServeArgs, limits: &Limits) -> Result<serve::Trust> {
    let server_quota = limits.server_quota();
    let quota = Quota {
        max_cells: a.quota_cells.unwrap_or(server_quota.max_cells),
        max_packs: a.quota_packs.unwrap_or(server_quota.max_packs),
    };
    let auth = match &a.tokens {
        Some(path) => Auth::from_file(path, quota)?,
        None => {
            let loopback = match &a.addr {
                Address::Tcp(addr) => addr.ip().is_loopback(),
                // A unix socket is guarded by its file's permissions; a URL is refused at bind.
                Address::TcpUri(_) | Address::Unix(_) => true,
            };
            if !loopback && !a.insecure {
                bail!(
                    "--addr {} is not loopback and no --tokens is given: anyone who reaches it \
                     could use the server; give --tokens FILE, or --insecure to serve it open",
                    a.addr
                );
            }
            Auth::open(quota)
        }
    };
    let tls = match (&a.tls_cert, &a.tls_key) {
        (Some(cert), Some(key)) => {
            if matches!(a.addr, Address::Unix(_)) {
                bail!("TLS is for TCP: a unix:PATH socket is protected by its file permissions");
            }
            let read = |p: &PathBuf| {
                std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))
            };
            Some(tonic::transport::Identity::from_pem(
                read(cert)?,
                read(key)?,
            ))
        }
        _ => None,
    };
    Ok(serve::Trust { auth, tls })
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
    };
    let trust = trust(&a, &limits)?;
    let spin = match a.spin_us {
        0 => None,
        us => Some(
            Spin::new(Duration::from_micros(us)).map_err(|e| anyhow::anyhow!("--spin-us: {e}"))?,
        ),
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match (&a.tokens, &a.addr) {
        (Some(path), _) => {
            tracing::info!(tokens = %path.display(), names = ?trust.auth.names(), "battery.v1 needs a token")
        }
        (None, Address::Tcp(addr)) if !addr.ip().is_loopback() => {
            tracing::warn!("--insecure: no --tokens, and listening beyond loopback: every client is trusted")
        }
        (None, _) => tracing::warn!(
            "no --tokens: every client is trusted, so the server listens on loopback (or a unix socket) only"
        ),
    }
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
        serve::serve(
            listener,
            metrics,
            limits,
            trust,
            spin,
            serve::termination_signal(),
        )
        .await
    });
    // A step still running on a blocking thread would hold a plain drop of the runtime
    // for as long as it takes (31 s for one 65,536-cell step of an hour): give it 1 s.
    runtime.shutdown_timeout(Duration::from_secs(1));
    result
}

//! `battery-sim bench`: a load generator against a running `battery-sim serve`, reported
//! against the in-process model and a raw ping-pong measured in the same run (what it
//! measures and how: docs/server.md, "Load generator").

use super::pingpong;
use anyhow::{Context, Result};
use battery_proto::credentials::{CredentialFlags, Credentials};
use battery_proto::transport::{self, Address, PlantChannel};
use battery_proto::v1 as pb;
use clap::Args;
use pb::plant_service_client::PlantServiceClient;
use std::time::{Duration, Instant};

/// Flags of `battery-sim bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Server to load: http://HOST:PORT, https://HOST:PORT or unix:PATH.
    #[arg(long, required_unless_present = "in_process")]
    pub endpoint: Option<String>,
    /// The server's CA and the client's token.
    #[command(flatten)]
    pub credentials: CredentialFlags,
    /// No server: step the vector and the scalar stepper on the same cells in one run and
    /// report cell-seconds per second of each and their ratio.
    #[arg(long)]
    pub in_process: bool,
    /// Concurrent clients, each with its own connection and pack.
    #[arg(long, default_value_t = 1)]
    pub clients: usize,
    /// Cells per pack.
    #[arg(long, default_value_t = 1)]
    pub cells: u32,
    /// How long to load the server, s.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Step over the bidirectional stream instead of unary calls.
    #[arg(long)]
    pub stream: bool,
    /// Control step of the packs, s.
    #[arg(long, default_value_t = 60.0)]
    pub dt: f64,
    /// Most steps per client (a bound on the load, whatever the time).
    #[arg(long, default_value_t = 1_000_000)]
    pub max_steps: u64,
    /// Skip the in-process baseline.
    #[arg(long)]
    pub no_baseline: bool,
}

/// Longest the raw ping-pong runs on each side of the load, s.
const RAW_SECONDS: f64 = 1.0;

/// Most raw round trips on each side of the load.
const RAW_MAX_ROUND_TRIPS: usize = 100_000;

#[derive(Debug, Default)]
struct ClientReport {
    steps: u64,
    errors: u64,
    latencies_us: Vec<u32>,
    /// Steps whose response reported the server's own time (`StepTiming`).
    clocks: Vec<StepClock>,
}

/// One step as the client and the server timed it, us.
#[derive(Debug, Clone, Copy)]
struct StepClock {
    latency_us: f64,
    server_us: f64,
    physics_us: f64,
}

/// Runs the load and prints a table and a last line of JSON.
pub fn run(a: BenchArgs) -> Result<()> {
    anyhow::ensure!(
        a.clients >= 1 && a.cells >= 1,
        "--clients and --cells must be at least 1"
    );
    anyhow::ensure!(
        a.seconds > 0.0 && a.seconds <= 3600.0,
        "--seconds must lie in (0, 3600]"
    );
    if a.in_process {
        return super::bench_in_process::run(a.cells as usize, a.dt, a.seconds);
    }
    let endpoint = a.endpoint.as_deref().context("--endpoint is required")?;
    let raw_transport = match Address::endpoint(endpoint).context("bad --endpoint")? {
        Address::Unix(_) => pingpong::Transport::Unix,
        Address::Tcp(_) | Address::TcpUri(_) => pingpong::Transport::Tcp,
    };
    let baseline = if a.no_baseline {
        None
    } else {
        Some(super::bench_in_process::cell_steps_per_s(
            a.cells as usize,
            a.dt,
            a.seconds.min(3.0),
        )?)
    };
    // One thread: the load generator's own cross-thread wake-ups would otherwise dominate
    // the latency of small steps.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    // Half of each raw ping-pong before the load and half after, so that a machine whose
    // load changes during the run weighs on every figure alike.
    let raw_time = Duration::from_secs_f64((a.seconds / 2.0).min(RAW_SECONDS));
    let raw_half =
        |peer| pingpong::round_trips_us(raw_transport, peer, raw_time, RAW_MAX_ROUND_TRIPS);
    let mut raw_us = raw_half(pingpong::Peer::Process)?;
    let mut raw_thread_us = raw_half(pingpong::Peer::Thread)?;
    let (reports, wall_s) = runtime.block_on(load(&a))?;
    raw_us.extend(raw_half(pingpong::Peer::Process)?);
    raw_thread_us.extend(raw_half(pingpong::Peer::Thread)?);
    raw_us.sort_unstable();
    raw_thread_us.sort_unstable();
    let raw_p50_us = percentile(&raw_us, 0.5);
    let raw_thread_p50_us = percentile(&raw_thread_us, 0.5);
    let steps: u64 = reports.iter().map(|r| r.steps).sum();
    let errors: u64 = reports.iter().map(|r| r.errors).sum();
    let split = ServerSplit::of(&reports);
    let mut lat: Vec<u32> = reports.into_iter().flat_map(|r| r.latencies_us).collect();
    lat.sort_unstable();
    let pct = |q: f64| percentile(&lat, q);
    let cell_steps_per_s = steps as f64 * a.cells as f64 / wall_s;
    println!(
        "{} clients x {} cells, dt {} s, {}: {} steps in {:.2} s",
        a.clients,
        a.cells,
        a.dt,
        if a.stream { "stream" } else { "unary" },
        steps,
        wall_s
    );
    println!(
        "cell-steps/s {:.0}   step latency p50 {} us, p99 {} us   errors {}",
        cell_steps_per_s,
        pct(0.5),
        pct(0.99),
        errors
    );
    println!(
        "raw ping-pong over {}, {} bytes each way, to a second process: p50 {} us ({} round \
         trips); gRPC p50 - raw p50 = {} us; to a thread of this process: p50 {} us",
        raw_transport.name(),
        pingpong::MESSAGE_BYTES,
        raw_p50_us,
        raw_us.len(),
        i64::from(pct(0.5)) - i64::from(raw_p50_us),
        raw_thread_p50_us
    );
    println!(
        "server time per step p50 {:.0} us = physics p50 {:.0} us + the rest p50 {:.0} us; \
         latency beyond the server p50 {:.0} us (codecs, HTTP/2, network)",
        split.server_p50_us, split.physics_p50_us, split.rest_p50_us, split.outside_p50_us
    );
    let ratio = baseline.map(|b| {
        println!("in-process baseline (same pack size and dt): {b:.0} cell-steps/s, {:.1} us a step; gRPC / in-process = {:.2}", a.cells as f64 / b * 1e6, cell_steps_per_s / b);
        cell_steps_per_s / b
    });
    println!(
        "{{\"cell_steps_per_s\": {:.1}, \"p50_us\": {}, \"p99_us\": {}, \"errors\": {}, \"in_process_cell_steps_per_s\": {}, \"ratio_to_in_process\": {}, \"in_process_step_us\": {}, \"raw_p50_us\": {}, \"raw_thread_p50_us\": {}, \"transport\": \"{}\", \"server_p50_us\": {:.1}, \"physics_p50_us\": {:.1}, \"rest_p50_us\": {:.1}, \"outside_p50_us\": {:.1}}}",
        cell_steps_per_s,
        pct(0.5),
        pct(0.99),
        errors,
        baseline.map_or("null".to_string(), |b| format!("{b:.1}")),
        ratio.map_or("null".to_string(), |r| format!("{r:.3}")),
        baseline.map_or("null".to_string(), |b| format!("{:.1}", a.cells as f64 / b * 1e6)),
        raw_p50_us,
        raw_thread_p50_us,
        raw_transport.name(),
        split.server_p50_us,
        split.physics_p50_us,
        split.rest_p50_us,
        split.outside_p50_us
    );
    Ok(())
}

/// The value at quantile `q` of `sorted` (the default when it is empty).
fn percentile<T: Copy + Default>(sorted: &[T], q: f64) -> T {
    if sorted.is_empty() {
        T::default()
    } else {
        sorted[((sorted.len() - 1) as f64 * q).round() as usize]
    }
}

/// The server's time per step at p50, split into physics and the rest, and the latency
/// beyond it. Each rest (and each beyond) is of one step, so the medians need not add up.
#[derive(Debug)]
struct ServerSplit {
    server_p50_us: f64,
    physics_p50_us: f64,
    rest_p50_us: f64,
    outside_p50_us: f64,
}

impl ServerSplit {
    fn of(reports: &[ClientReport]) -> Self {
        let clocks: Vec<StepClock> = reports.iter().flat_map(|r| r.clocks.clone()).collect();
        let median = |f: fn(&StepClock) -> f64| {
            let mut v: Vec<f64> = clocks.iter().map(f).collect();
            v.sort_unstable_by(f64::total_cmp);
            percentile(&v, 0.5)
        };
        Self {
            server_p50_us: median(|c| c.server_us),
            physics_p50_us: median(|c| c.physics_us),
            rest_p50_us: median(|c| c.server_us - c.physics_us),
            outside_p50_us: median(|c| c.latency_us - c.server_us),
        }
    }
}

async fn load(a: &BenchArgs) -> Result<(Vec<ClientReport>, f64)> {
    let mut clients = Vec::new();
    let endpoint = a.endpoint.as_deref().context("--endpoint is required")?;
    let credentials = Credentials::load(&a.credentials)?;
    for _ in 0..a.clients {
        let channel = transport::connect(endpoint, &credentials).await?;
        let mut client = PlantServiceClient::new(channel).max_decoding_message_size(usize::MAX);
        let created = client
            .create_pack(pb::CreatePackRequest {
                num_cells: a.cells,
                control_step_s: Some(a.dt),
                auto_reset: true,
                ..Default::default()
            })
            .await
            .context("CreatePack failed")?
            .into_inner();
        let info = created.info.context("CreatePack returned no info")?;
        clients.push((client, info));
    }
    let deadline = Instant::now() + Duration::from_secs_f64(a.seconds);
    let start = Instant::now();
    let mut tasks = Vec::new();
    for (client, info) in clients {
        let (stream, max_steps) = (a.stream, a.max_steps);
        tasks.push(tokio::spawn(async move {
            drive(client, info, stream, deadline, max_steps).await
        }));
    }
    let mut reports = Vec::new();
    for t in tasks {
        reports.push(t.await?);
    }
    Ok((reports, start.elapsed().as_secs_f64()))
}

async fn drive(
    mut client: PlantServiceClient<PlantChannel>,
    info: pb::PackInfo,
    stream: bool,
    deadline: Instant,
    max_steps: u64,
) -> ClientReport {
    let mut report = ClientReport::default();
    // 1C: always inside the default limits; auto-reset keeps episodes going.
    let request = pb::StepRequest {
        pack_id: info.pack_id.clone(),
        charge_current_a: vec![info.one_c_current_a; info.num_cells as usize],
    };
    if stream {
        let (tx, rx) = tokio::sync::mpsc::channel(1);
        let mut responses = match client
            .step_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
        {
            Ok(r) => r.into_inner(),
            Err(_) => {
                report.errors += 1;
                return report;
            }
        };
        while Instant::now() < deadline && report.steps < max_steps {
            let t0 = Instant::now();
            if tx.send(request.clone()).await.is_err() {
                report.errors += 1;
                break;
            }
            match responses.message().await {
                Ok(Some(r)) => record(&mut report, t0, &r),
                _ => {
                    report.errors += 1;
                    break;
                }
            }
        }
        drop(tx);
    } else {
        while Instant::now() < deadline && report.steps < max_steps {
            let t0 = Instant::now();
            match client.step(request.clone()).await {
                Ok(r) => record(&mut report, t0, r.get_ref()),
                Err(_) => report.errors += 1,
            }
        }
    }
    let _ = client
        .delete_pack(pb::DeletePackRequest {
            pack_id: info.pack_id,
        })
        .await;
    report
}

fn record(report: &mut ClientReport, t0: Instant, response: &pb::StepResponse) {
    let latency = t0.elapsed();
    report.steps += 1;
    report
        .latencies_us
        .push(latency.as_micros().min(u32::MAX as u128) as u32);
    if let Some(t) = &response.timing {
        report.clocks.push(StepClock {
            latency_us: latency.as_secs_f64() * 1e6,
            server_us: t.server_time_s * 1e6,
            physics_us: t.physics_time_s * 1e6,
        });
    }
}

//! A soak: 16 clients x 256 cells for 60 s, each on its own connection, stepping by
//! stream and unary calls with random stream resets and cancelled (deadline) steps. No
//! error beyond the ones provoked, and the server's memory back near its start once the
//! packs are gone.

use battery_e2e::Server;
use battery_proto::v1 as pb;
use pb::plant_service_client::PlantServiceClient;
use std::time::{Duration, Instant};
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;
use tonic::Code;

const CLIENTS: u64 = 16;
const CELLS: u32 = 256;
const SOAK: Duration = Duration::from_secs(60);
/// The warm-up round before "start" is read (see the test's comment).
const WARM_UP: Duration = Duration::from_secs(10);
/// Packs a client left behind (a stream half-closed before its reset ends cleanly, and
/// its pack stays) are reaped after this; every live pack is stepped far more often.
const IDLE_TIMEOUT: Duration = Duration::from_secs(3);
/// At most this many actions per client, whatever the machine's speed.
const MAX_ACTIONS: u32 = 20_000;

/// A small deterministic generator (xorshift64*), one per client.
struct Dice(u64);

impl Dice {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) % n
    }
}

fn step(pack_id: &str) -> pb::StepRequest {
    pb::StepRequest {
        pack_id: pack_id.to_string(),
        charge_current_a: vec![60.0; CELLS as usize],
    }
}

async fn new_pack(c: &mut PlantServiceClient<Channel>, seed: u64) -> String {
    c.create_pack(pb::CreatePackRequest {
        num_cells: CELLS,
        control_step_s: Some(30.0),
        auto_reset: true,
        seed,
        ..Default::default()
    })
    .await
    .expect("create a pack")
    .into_inner()
    .info
    .expect("info")
    .pack_id
}

/// What one client saw.
#[derive(Debug, Default)]
struct Tally {
    steps: u64,
    resets: u64,
    cancelled: u64,
    unexpected: Vec<String>,
}

/// One client: random actions until `until`, then deletes its pack.
async fn client(server_endpoint: String, seed: u64, until: Instant) -> Tally {
    let channel = Channel::from_shared(server_endpoint)
        .expect("endpoint")
        .connect()
        .await
        .expect("connect");
    let mut c = PlantServiceClient::new(channel);
    let mut dice = Dice(seed * 0x9e37_79b9 + 1);
    let mut tally = Tally::default();
    let mut id = new_pack(&mut c, seed).await;
    let mut last_reset: Option<Instant> = None;
    let mut actions = 0;
    while Instant::now() < until && actions < MAX_ACTIONS {
        actions += 1;
        let outcome: Result<(), (&str, tonic::Status)> = match dice.below(4) {
            // A stream of a few steps, closed cleanly.
            0 => {
                let (tx, rx) = tokio::sync::mpsc::channel(1);
                let mut responses = c
                    .step_stream(ReceiverStream::new(rx))
                    .await
                    .expect("open a stream")
                    .into_inner();
                let mut outcome = Ok(());
                for _ in 0..1 + dice.below(20) {
                    tx.send(step(&id)).await.expect("send");
                    match responses.message().await {
                        Ok(Some(_)) => tally.steps += 1,
                        Ok(None) => tally.unexpected.push("stream ended early".into()),
                        Err(e) => {
                            outcome = Err(("stream step", e));
                            break;
                        }
                    }
                }
                drop(tx);
                if let Ok(Some(_)) = responses.message().await {
                    tally
                        .unexpected
                        .push("a response after the stream's end".into());
                }
                outcome
            }
            // A stream reset, mid-step or just after one.
            1 => {
                let (tx, rx) = tokio::sync::mpsc::channel(1);
                let mut responses = c
                    .step_stream(ReceiverStream::new(rx))
                    .await
                    .expect("open a stream")
                    .into_inner();
                tx.send(step(&id)).await.expect("send");
                let first = responses.message().await;
                if let Ok(Some(_)) = first {
                    tally.steps += 1;
                    tx.send(step(&id)).await.expect("send");
                    tokio::time::sleep(Duration::from_micros(dice.below(3_000))).await;
                }
                drop((responses, tx));
                tally.resets += 1;
                last_reset = Some(Instant::now());
                match first {
                    Err(e) => Err(("first step of a stream", e)),
                    _ => Ok(()),
                }
            }
            // A unary step whose deadline may pass mid-step; a pack cut short is reset.
            2 => {
                let mut req = tonic::Request::new(step(&id));
                req.set_timeout(Duration::from_micros(200 + dice.below(3_000)));
                match c.step(req).await {
                    Ok(_) => {
                        tally.steps += 1;
                        Ok(())
                    }
                    Err(e) if matches!(e.code(), Code::DeadlineExceeded | Code::Cancelled) => {
                        tally.cancelled += 1;
                        Ok(())
                    }
                    Err(e) => Err(("deadline step", e)),
                }
            }
            // Plain unary steps.
            _ => {
                let mut outcome = Ok(());
                for _ in 0..1 + dice.below(5) {
                    match c.step(step(&id)).await {
                        Ok(_) => tally.steps += 1,
                        Err(e) => {
                            outcome = Err(("unary step", e));
                            break;
                        }
                    }
                }
                outcome
            }
        };
        // What a reset stream or an abandoned step provokes: the pack cut short (a step
        // given up on may reach it after later calls, each call being its own HTTP/2
        // stream in no set order), or deleted with its stream. Both are healed.
        let provoked = tally.cancelled > 0 || last_reset.is_some();
        match outcome {
            Ok(()) => {}
            Err((_, e)) if provoked && e.code() == Code::FailedPrecondition => {
                let healed = c
                    .reset_cells(pb::ResetCellsRequest {
                        pack_id: id.clone(),
                        cells: vec![],
                        initial: None,
                        ..Default::default()
                    })
                    .await;
                match healed {
                    Ok(_) => {}
                    Err(e) if e.code() == Code::NotFound => id = new_pack(&mut c, seed).await,
                    Err(e) => tally.unexpected.push(format!("reset after a cut: {e:?}")),
                }
            }
            Err((_, e)) if provoked && e.code() == Code::NotFound => {
                id = new_pack(&mut c, seed).await;
            }
            Err((what, e)) => {
                tally
                    .unexpected
                    .push(format!("{what}: {:?} {}", e.code(), e.message()))
            }
        }
    }
    // The pack may be gone already when a stream reset came last.
    match c.delete_pack(pb::DeletePackRequest { pack_id: id }).await {
        Err(e) if e.code() != Code::NotFound || (last_reset.is_none() && tally.cancelled == 0) => {
            tally.unexpected.push(format!("delete: {e:?}"))
        }
        _ => {}
    }
    tally
}

/// Runs the clients until `until`; returns their tallies.
async fn round(server: &Server, until: Instant) -> Vec<Tally> {
    let clients: Vec<_> = (0..CLIENTS)
        .map(|k| tokio::spawn(client(server.endpoint.clone(), k + 1, until)))
        .collect();
    let mut tallies = Vec::new();
    for c in clients {
        tallies.push(c.await.expect("client task"));
    }
    tallies
}

/// Packs the server holds, from its metrics.
fn packs_held(server: &Server) -> u64 {
    let text = server.scrape();
    text.lines()
        .find_map(|l| l.strip_prefix("battery_sim_packs "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no battery_sim_packs in the scrape:\n{text}"))
}

/// The server's RSS once its packs are gone (deleted by their clients, with their streams,
/// or reaped after the idle timeout) and it has settled: the lowest of a few readings over
/// 1 s.
async fn settled_rss(server: &Server) -> u64 {
    let deadline = Instant::now() + IDLE_TIMEOUT * 4;
    while packs_held(server) > 0 {
        assert!(
            Instant::now() < deadline,
            "{} packs still held {IDLE_TIMEOUT:?} after the clients stopped",
            packs_held(server)
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let mut lowest = u64::MAX;
    for _ in 0..10 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        lowest = lowest.min(server.rss_bytes());
    }
    lowest
}

/// "Start" is the RSS after a 10 s warm-up round of the same clients and actions, their
/// packs gone. A cold process has not yet made its threads (tokio's, rayon's), touched the
/// pages of the binary that serving uses (about 2.4 MiB of it), or grown its allocator
/// arenas (main and one for each of the few threads that allocate) to their working set;
/// none of that is a leak, and none of it grows again. Measured (docs/faults.md, heaptrack
/// and /proc/PID/smaps): the live heap is the same after 3 s and after 93 s (858 and 870
/// KiB), and the RSS after 3, 33, 63 and 93 s of this traffic is 10.5, 11.3, 11.3 and 11.3
/// MiB: the working set is reached within the first tens of seconds, then flat. What must
/// not happen is growth over the next minute: a deliberate leak of 256 bytes per step
/// took it from 12.7 to 25.2 MiB.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_clients_soak_for_a_minute_and_memory_comes_back() {
    let idle_s = IDLE_TIMEOUT.as_secs_f64().to_string();
    let server = Server::start(&["--metrics-addr", "127.0.0.1:0", "--idle-timeout-s", &idle_s]);
    let warm_up = round(&server, Instant::now() + WARM_UP).await;
    let unexpected: Vec<&String> = warm_up.iter().flat_map(|t| &t.unexpected).collect();
    assert!(unexpected.is_empty(), "warm-up: {unexpected:#?}");
    let start_rss = settled_rss(&server).await;

    let tallies = round(&server, Instant::now() + SOAK).await;
    let end_rss = settled_rss(&server).await;
    let steps: u64 = tallies.iter().map(|t| t.steps).sum();
    let resets: u64 = tallies.iter().map(|t| t.resets).sum();
    let cancelled: u64 = tallies.iter().map(|t| t.cancelled).sum();
    println!(
        "{steps} steps, {resets} stream resets, {cancelled} cancelled steps; RSS {:.1} MiB at \
         the start, {:.1} MiB at the end",
        start_rss as f64 / (1 << 20) as f64,
        end_rss as f64 / (1 << 20) as f64
    );
    let unexpected: Vec<&String> = tallies.iter().flat_map(|t| &t.unexpected).collect();
    assert!(unexpected.is_empty(), "{unexpected:#?}");
    assert!(
        resets > 0 && cancelled > 0,
        "the soak provoked what it should"
    );
    let mut c = server.client().await;
    let info = c
        .get_server_info(pb::GetServerInfoRequest {})
        .await
        .expect("the server still answers");
    assert!(info.into_inner().limits.is_some());
    assert!(
        (end_rss as f64) <= start_rss as f64 * 1.10,
        "RSS grew from {start_rss} to {end_rss} bytes"
    );
}

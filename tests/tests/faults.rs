//! Work bounded by its caller: a step whose caller gives up stops, a refused step costs
//! nothing, SIGTERM does not wait for a step; and the metrics endpoint counts it all.

use battery_e2e::{new_pack, Server};
use battery_proto::v1 as pb;
use std::time::{Duration, Instant};
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;

/// The biggest pack at the longest control step: 65,536 cells x 360 sub-steps, about 30 s
/// of both cores here, over the default work cap (so these servers raise it).
const BIG_CELLS: u32 = 65_536;
const BIG_DT_S: f64 = 3_600.0;
const BIG_WORK_CAP: &str = "30000000";

fn big_pack() -> pb::CreatePackRequest {
    pb::CreatePackRequest {
        num_cells: BIG_CELLS,
        control_step_s: Some(BIG_DT_S),
        ..Default::default()
    }
}

fn step(pack_id: &str, num_cells: u32) -> pb::StepRequest {
    pb::StepRequest {
        pack_id: pack_id.to_string(),
        charge_current_a: vec![30.0; num_cells as usize],
    }
}

/// Watches the server's CPU time from `since` (when the caller gave up) for 1 s, and
/// returns how much it burnt after `since` and when its clock last moved, from `since`.
async fn cpu_after(
    server: &Server,
    since: Instant,
    cpu_at_since: Duration,
) -> (Duration, Duration) {
    let mut last = cpu_at_since;
    let mut last_moved = Duration::ZERO;
    while since.elapsed() < Duration::from_secs(1) {
        tokio::time::sleep(Duration::from_millis(5)).await;
        let now = server.cpu_time();
        if now > last {
            last = now;
            last_moved = since.elapsed();
        }
    }
    (last - cpu_at_since, last_moved)
}

/// Both ways a caller gives up: a unary deadline and a stream reset. Without cancellation
/// either leaves both cores busy for the step's remaining ~30 s.
///
/// The bound: the server reads the token before every group of four cells (at most 4 ms of
/// one core at this control step), tonic drops the call at the deadline within a timer
/// tick, and the kernel accounts CPU in 10 ms ticks. On this shared 2-core machine a
/// worker may also wait tens of ms for a core before it sees the token; 100 ms of CPU
/// (about 50 ms of both cores) and no tick later than 250 ms leave room for that and still
/// fail by far a step that runs on.
#[tokio::test]
async fn a_step_whose_caller_gives_up_stops_burning_cpu() {
    let server = Server::start(&[
        "--max-cell-substeps-per-step",
        BIG_WORK_CAP,
        "--metrics-addr",
        "127.0.0.1:0",
    ]);
    let mut c = server.client().await;
    let id = new_pack(&mut c, big_pack()).await;

    // A unary step with a 1 s deadline.
    let mut req = tonic::Request::new(step(&id, BIG_CELLS));
    req.set_timeout(Duration::from_secs(1));
    let e = c.step(req).await.unwrap_err();
    let (gave_up, cpu0) = (Instant::now(), server.cpu_time());
    assert!(
        matches!(e.code(), Code::DeadlineExceeded | Code::Cancelled),
        "{e:?}"
    );
    let (burnt, last_moved) = cpu_after(&server, gave_up, cpu0).await;
    println!("deadline: {burnt:?} of CPU after the deadline, last tick {last_moved:?} after it");
    assert!(burnt <= Duration::from_millis(100), "burnt {burnt:?}");
    assert!(
        last_moved <= Duration::from_millis(250),
        "still busy at {last_moved:?}"
    );

    // The pack knows its step was cut short, until it is wholly reset.
    let e = c.step(step(&id, BIG_CELLS)).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(
        e.message().contains("cancelled part-way"),
        "{}",
        e.message()
    );
    c.reset_cells(pb::ResetCellsRequest {
        pack_id: id.clone(),
        cells: vec![],
        initial: None,
        ..Default::default()
    })
    .await
    .unwrap();

    // A stream whose client resets it mid-step (the healed pack steps again).
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    let mut responses = c
        .step_stream(ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    tx.send(step(&id, BIG_CELLS)).await.unwrap();
    let busy_from = server.cpu_time();
    let waited = tokio::time::timeout(Duration::from_secs(1), responses.message()).await;
    assert!(
        waited.is_err(),
        "the step cannot be done in 1 s: {waited:?}"
    );
    let busy = server.cpu_time() - busy_from;
    assert!(
        busy >= Duration::from_millis(200),
        "the stream's step was running: {busy:?} of CPU in 1 s"
    );
    drop((responses, tx));
    let (gave_up, cpu0) = (Instant::now(), server.cpu_time());
    let (burnt, last_moved) = cpu_after(&server, gave_up, cpu0).await;
    println!("stream reset: {burnt:?} of CPU after it, last tick {last_moved:?} after it");
    assert!(burnt <= Duration::from_millis(100), "burnt {burnt:?}");
    assert!(
        last_moved <= Duration::from_millis(250),
        "still busy at {last_moved:?}"
    );

    let text = server.scrape();
    assert!(
        text.lines()
            .any(|l| l == "battery_sim_cancelled_steps_total 2"),
        "{text}"
    );
    assert!(
        text.lines()
            .any(|l| l == "battery_sim_refused_requests_total{code=\"FailedPrecondition\"} 1"),
        "{text}"
    );
}

/// The work cap refuses a pack whose steps would be too big before building any cell: the
/// refusal costs the server no measurable CPU, where building those cells takes seconds.
#[tokio::test]
async fn the_work_cap_refuses_before_any_work() {
    let server = Server::start(&[]);
    let mut c = server.client().await;
    let before = server.cpu_time();
    let started = Instant::now();
    let e = c.create_pack(big_pack()).await.unwrap_err();
    let (took, burnt) = (started.elapsed(), server.cpu_time() - before);
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("max_cell_substeps_per_step"),
        "{}",
        e.message()
    );
    println!("refused in {took:?}, {burnt:?} of server CPU");
    // Two 10 ms ticks of slack for the connection's own work.
    assert!(burnt <= Duration::from_millis(20), "burnt {burnt:?}");
}

/// SIGTERM with the biggest step in flight: the step is stopped, its caller told
/// UNAVAILABLE, and the process exits well within the drain period (5 s) plus 1 s.
#[tokio::test]
async fn sigterm_stops_a_step_in_flight_and_exits_within_the_drain() {
    let mut server = Server::start(&["--max-cell-substeps-per-step", BIG_WORK_CAP]);
    let mut c = server.client().await;
    let id = new_pack(&mut c, big_pack()).await;
    let mut stepper = c.clone();
    let stepping = tokio::spawn(async move { stepper.step(step(&id, BIG_CELLS)).await });
    tokio::time::sleep(Duration::from_millis(500)).await;
    let started = Instant::now();
    let exit = tokio::task::spawn_blocking(move || server.terminate(Duration::from_secs(40)))
        .await
        .unwrap();
    let took = started.elapsed();
    let exit = exit.expect("the server did not exit");
    println!("exited {took:?} after SIGTERM");
    assert!(exit.success(), "exit status {exit:?}");
    // 5 s of drain and 1 s, the bound; only a step that ran on would pass it.
    assert!(took < Duration::from_secs(6), "exit took {took:?}");
    let e = stepping.await.unwrap().unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "{e:?}");
}

/// A scrape after some traffic shows what happened: packs and cells held, steps, their
/// latency histogram, refusals by code and each owner's usage.
#[tokio::test]
async fn the_metrics_endpoint_counts_what_the_server_did() {
    let server = Server::start(&["--metrics-addr", "127.0.0.1:0"]);
    let mut c = server.client().await;
    let small = |num_cells| pb::CreatePackRequest {
        num_cells,
        control_step_s: Some(30.0),
        ..Default::default()
    };
    let a = new_pack(&mut c, small(3)).await;
    let b = new_pack(&mut c, small(5)).await;
    for _ in 0..4 {
        c.step(step(&a, 3)).await.unwrap();
    }
    c.step(step(&b, 5)).await.unwrap();
    let mut nan = step(&a, 3);
    nan.charge_current_a[1] = f64::NAN;
    assert_eq!(c.step(nan).await.unwrap_err().code(), Code::InvalidArgument);
    let unknown = c.step(step("pack-nope", 1)).await.unwrap_err();
    assert_eq!(unknown.code(), Code::NotFound);
    c.delete_pack(pb::DeletePackRequest { pack_id: b })
        .await
        .unwrap();

    let text = server.scrape();
    for line in [
        "battery_sim_packs 1",
        "battery_sim_cells 3",
        "battery_sim_steps_total 5",
        "battery_sim_step_seconds_count 5",
        "battery_sim_step_seconds_bucket{le=\"+Inf\"} 5",
        "battery_sim_refused_requests_total{code=\"InvalidArgument\"} 1",
        "battery_sim_refused_requests_total{code=\"NotFound\"} 1",
        "battery_sim_owner_steps_total{owner=\"anonymous\"} 5",
        "battery_sim_owner_cell_steps_total{owner=\"anonymous\"} 17",
        "# EOF",
    ] {
        assert!(text.lines().any(|l| l == line), "no `{line}` in\n{text}");
    }
}

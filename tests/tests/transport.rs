//! The plant over a Unix socket (`serve --addr unix:PATH`) against the same plant over TCP,
//! with every Rust client (bench, ddpg-agent, a tonic channel), and bad addresses refused.

use battery_e2e::{binary, Scratch, Server};
use battery_proto::v1 as pb;
use pb::plant_service_client::PlantServiceClient;
use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

fn unix_addr(path: &Path) -> String {
    format!("unix:{}", path.display())
}

fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(binary(bin))
        .args(args)
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("RUST_LOG", "warn")
        .output()
        .unwrap_or_else(|e| panic!("run {bin}: {e}"))
}

fn succeeds(bin: &str, args: &[&str]) -> String {
    let out = run(bin, args);
    assert!(
        out.status.success(),
        "{bin} {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `bin` expecting a clean failure (exit 1, no panic); returns its stderr.
fn fails(bin: &str, args: &[&str]) -> String {
    let out = run(bin, args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{bin} {args:?} should fail");
    assert!(
        !stderr.contains("panicked"),
        "{bin} {args:?} panicked:\n{stderr}"
    );
    stderr
}

/// The JSON line that ends `battery-sim bench`.
fn bench(endpoint: &str, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "bench",
        "--endpoint",
        endpoint,
        "--cells",
        "1",
        "--seconds",
        "0.4",
        "--max-steps",
        "200",
        "--no-baseline",
    ];
    args.extend(extra);
    let out = succeeds("battery-sim", &args);
    let last = out.lines().last().expect("bench printed nothing");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("bad JSON line {last:?}: {e}"))
}

fn create() -> pb::CreatePackRequest {
    pb::CreatePackRequest {
        num_cells: 3,
        observation: pb::ObservationMode::Outputs as i32,
        seed: 7,
        initial: Some(pb::InitialConditions {
            kind: Some(pb::initial_conditions::Kind::Random(pb::RandomInitial {
                start: Some(pb::random_initial::Start::Soc(pb::Range {
                    min: 0.2,
                    max: 0.4,
                })),
                temp_k: None,
            })),
        }),
        ..Default::default()
    }
}

/// Creates a pack and steps it twice by unary calls and twice over the stream.
async fn four_steps(
    mut client: PlantServiceClient<battery_proto::transport::PlantChannel>,
) -> Vec<pb::StepResponse> {
    let created = client.create_pack(create()).await.unwrap().into_inner();
    let info = created.info.unwrap();
    let request = |current_a: f64| pb::StepRequest {
        pack_id: info.pack_id.clone(),
        charge_current_a: vec![current_a; 3],
    };
    let mut out = Vec::new();
    for c in [10.0, 40.0] {
        out.push(client.step(request(c)).await.unwrap().into_inner());
    }
    let requests = tokio_stream::iter([request(80.0), request(20.0)]);
    let mut responses = client.step_stream(requests).await.unwrap().into_inner();
    while let Some(r) = responses.message().await.unwrap() {
        out.push(r);
    }
    out
}

#[tokio::test]
async fn a_unix_socket_serves_the_same_plant_as_tcp_to_every_client() {
    let dir = Scratch::new("unix");
    let socket = dir.path("plant.sock");
    let mut server = Server::start_at(&unix_addr(&socket), &[]);
    assert_eq!(
        server.addr,
        unix_addr(&socket),
        "the listening line names the socket"
    );
    let tcp = Server::start(&[]);

    let over_unix = four_steps(PlantServiceClient::new(
        battery_proto::transport::connect(&server.endpoint, &Default::default())
            .await
            .unwrap(),
    ))
    .await;
    let over_tcp = four_steps(PlantServiceClient::new(
        battery_proto::transport::connect(&tcp.endpoint, &Default::default())
            .await
            .unwrap(),
    ))
    .await;
    assert_eq!(over_unix.len(), 4);
    for (u, t) in over_unix.iter().zip(&over_tcp) {
        assert_eq!(u.step, t.step);
        assert_eq!(
            u.observations, t.observations,
            "same requests, same results"
        );
        assert_eq!(u.rewards, t.rewards);
        assert_eq!(u.measurements, t.measurements);
    }

    for (endpoint, transport) in [(&server.endpoint, "unix"), (&tcp.endpoint, "tcp")] {
        for mode in [&[][..], &["--stream"][..]] {
            let j = bench(endpoint, mode);
            assert_eq!(j["errors"], 0, "{j}");
            assert_eq!(j["transport"], transport, "{j}");
            assert!(j["cell_steps_per_s"].as_f64().unwrap() > 0.0, "{j}");
            assert!(j["p50_us"].as_u64().unwrap() > 0, "{j}");
            assert!(j["raw_p50_us"].is_u64(), "raw_p50_us missing: {j}");
            assert!(
                j["raw_thread_p50_us"].is_u64(),
                "raw_thread_p50_us missing: {j}"
            );
        }
    }

    let checkpoint_dir = dir.path("run");
    let run = checkpoint_dir.to_str().unwrap();
    succeeds(
        "ddpg-agent",
        &[
            "train",
            "--endpoint",
            &server.endpoint,
            "--episodes",
            "3",
            "--cells",
            "2",
            "--out",
            run,
        ],
    );
    assert!(checkpoint_dir.join("actor.ot").exists());
    let eval: serde_json::Value = serde_json::from_str(
        succeeds(
            "ddpg-agent",
            &[
                "eval",
                "--endpoint",
                &server.endpoint,
                "--checkpoint",
                checkpoint_dir.join("actor.ot").to_str().unwrap(),
            ],
        )
        .trim(),
    )
    .unwrap();
    assert!(eval["charge_time_s"].is_number(), "{eval}");

    let status = server
        .terminate(Duration::from_secs(10))
        .expect("the server exits on SIGTERM");
    assert!(status.success(), "{status:?}");
    assert!(!socket.exists(), "the socket is removed at exit");
}

#[test]
fn a_stale_socket_is_replaced_but_a_live_one_or_a_plain_file_is_not() {
    let dir = Scratch::new("stale");
    let socket = dir.path("plant.sock");
    // A socket whose listener is gone, as a killed server leaves it.
    drop(std::os::unix::net::UnixListener::bind(&socket).unwrap());
    assert!(socket.exists());
    let live = Server::start_at(&unix_addr(&socket), &[]);

    let e = fails("battery-sim", &["serve", "--addr", &unix_addr(&socket)]);
    assert!(e.contains("another server is accepting"), "{e}");
    drop(live);

    let file = dir.path("notes.txt");
    std::fs::write(&file, "keep me").unwrap();
    let e = fails("battery-sim", &["serve", "--addr", &unix_addr(&file)]);
    assert!(e.contains("not a socket"), "{e}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

#[test]
fn bad_addresses_and_endpoints_are_refused_with_what_is_expected() {
    for addr in ["localhost:1", "unix:", "http://127.0.0.1:1", "127.0.0.1"] {
        let e = fails("battery-sim", &["serve", "--addr", addr]);
        assert!(e.contains("unix:PATH"), "serve --addr {addr}: {e}");
    }
    let e = fails(
        "battery-sim",
        &["serve", "--addr", "unix:/nonexistent-dir/plant.sock"],
    );
    assert!(
        e.contains("cannot listen on unix:/nonexistent-dir/plant.sock"),
        "{e}"
    );

    let missing = "unix:/nonexistent-dir/plant.sock";
    for (bin, args) in [
        (
            "battery-sim",
            vec!["bench", "--endpoint", "ftp://127.0.0.1:1", "--no-baseline"],
        ),
        (
            "ddpg-agent",
            vec!["baseline", "cccv", "--endpoint", "ftp://h:1"],
        ),
    ] {
        let e = fails(bin, &args);
        assert!(
            e.contains("use http://HOST:PORT, https://HOST:PORT or unix:PATH"),
            "{bin}: {e}"
        );
    }
    for (bin, args) in [
        (
            "battery-sim",
            vec![
                "bench",
                "--endpoint",
                missing,
                "--no-baseline",
                "--seconds",
                "0.1",
            ],
        ),
        (
            "ddpg-agent",
            vec!["baseline", "cccv", "--endpoint", missing],
        ),
    ] {
        let e = fails(bin, &args);
        assert!(
            e.contains(&format!("cannot connect to {missing}")) && e.contains("No such file"),
            "{bin}: {e}"
        );
    }
}

/// `serve --spin-us`: steps are answered as without it over both transports, the server
/// spins only while steps come and sleeps again after the window, and a window out of
/// range is refused with its flag named.
#[test]
fn the_spin_mode_serves_the_same_steps_and_goes_back_to_sleep() {
    let dir = Scratch::new("spin");
    for addr in [
        "127.0.0.1:0".to_string(),
        unix_addr(&dir.path("plant.sock")),
    ] {
        let server = Server::start_at(&addr, &["--spin-us", "100000"]);
        let endpoint = if addr.starts_with("unix:") {
            server.addr.clone()
        } else {
            format!("http://{}", server.addr)
        };
        for mode in [&["--stream"][..], &[]] {
            let j = bench(&endpoint, mode);
            assert_eq!(j["errors"], 0, "{j}");
            assert!(j["cell_steps_per_s"].as_f64().unwrap() > 0.0, "{j}");
        }
        // The window is 100 ms: over a quiet second after it the server sleeps. A spinning
        // server would take about a second of CPU; a sleeping one takes the idle reaper's
        // ticks, a few ms (ticks of 10 ms, so allow a few of them on a loaded machine).
        std::thread::sleep(Duration::from_millis(300));
        let before = server.cpu_time();
        std::thread::sleep(Duration::from_secs(1));
        let quiet = server.cpu_time() - before;
        assert!(
            quiet < Duration::from_millis(300),
            "{addr}: {quiet:?} of CPU while quiet"
        );
    }
    let e = fails(
        "battery-sim",
        &["serve", "--addr", "127.0.0.1:0", "--spin-us", "2000000"],
    );
    assert!(e.contains("--spin-us") && e.contains("1000000"), "{e}");
}

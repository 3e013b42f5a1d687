//! Trust over the network: TLS with a CA made at run time, bearer tokens, packs that belong
//! to their token, per-token quotas, and the start-up refusals (a readable token file, an
//! open server off loopback).

use battery_e2e::{binary, created_pack_id, Scratch, Server};
use battery_proto::credentials::{CredentialFlags, Credentials};
use battery_proto::transport::{self, PlantChannel};
use battery_proto::v1 as pb;
use battery_sim::service::registry;
use pb::plant_service_client::PlantServiceClient;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tonic::Code;

const TOKEN_A: &str = "alice-token-0123456789";
const TOKEN_B: &str = "bob-token-9876543210ab";

/// Makes a CA (`ca.pem`), a server certificate for 127.0.0.1 and localhost signed by it
/// (`server.pem`, `server.key`), and an unrelated CA (`other-ca.pem`).
fn make_pki(dir: &Scratch) {
    let ca = |name: &str| {
        let mut params = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
        params
            .distinguished_name
            .push(rcgen::DnType::CommonName, name);
        params.key_usages = vec![
            rcgen::KeyUsagePurpose::KeyCertSign,
            rcgen::KeyUsagePurpose::DigitalSignature,
        ];
        let key = rcgen::KeyPair::generate().unwrap();
        let cert = params.self_signed(&key).unwrap();
        (cert, key)
    };
    let (ca_cert, ca_key) = ca("battery-e2e CA");
    let (other_cert, _) = ca("some other CA");
    let server_params =
        rcgen::CertificateParams::new(vec!["127.0.0.1".to_string(), "localhost".to_string()])
            .unwrap();
    let server_key = rcgen::KeyPair::generate().unwrap();
    let server_cert = server_params
        .signed_by(&server_key, &ca_cert, &ca_key)
        .unwrap();
    dir.file("ca.pem", &ca_cert.pem(), 0o644);
    dir.file("other-ca.pem", &other_cert.pem(), 0o644);
    dir.file("server.pem", &server_cert.pem(), 0o644);
    dir.file("server.key", &server_key.serialize_pem(), 0o600);
}

/// The token file of the tests: alice with her own quota, bob with the server's default.
fn token_file(dir: &Scratch) -> String {
    dir.file(
        "tokens",
        &format!(
            "# name token [cells=N] [packs=N]\nalice {TOKEN_A} cells=8 packs=2\nbob {TOKEN_B}\n"
        ),
        0o600,
    );
    dir.path_str("tokens")
}

/// Credentials of a client: the CA file (if any) and the token (if any).
fn credentials(dir: &Scratch, ca: Option<&str>, token: Option<&str>) -> Credentials {
    let token_file = token.map(|t| dir.file(&format!("token-{t}"), &format!("{t}\n"), 0o600));
    Credentials::load(&CredentialFlags {
        tls_ca: ca.map(|c| dir.path(c)),
        token_file,
    })
    .unwrap()
}

async fn client(
    endpoint: &str,
    credentials: &Credentials,
) -> anyhow::Result<PlantServiceClient<PlantChannel>> {
    Ok(PlantServiceClient::new(
        transport::connect(endpoint, credentials).await?,
    ))
}

fn create(num_cells: u32) -> pb::CreatePackRequest {
    pb::CreatePackRequest {
        num_cells,
        ..Default::default()
    }
}

async fn new_pack(c: &mut PlantServiceClient<PlantChannel>, num_cells: u32) -> String {
    created_pack_id(c.create_pack(create(num_cells)).await)
}

fn https(server: &Server) -> String {
    format!("https://{}", server.addr)
}

#[tokio::test]
async fn tls_handshake_works_with_the_ca_and_fails_without_it() {
    let dir = Scratch::new("tls");
    make_pki(&dir);
    let server = Server::start(&[
        "--tls-cert",
        &dir.path_str("server.pem"),
        "--tls-key",
        &dir.path_str("server.key"),
    ]);
    let endpoint = https(&server);
    let mut trusted = client(&endpoint, &credentials(&dir, Some("ca.pem"), None))
        .await
        .unwrap();
    let info = trusted
        .get_server_info(pb::GetServerInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(info.protocol, "battery.v1");

    for (what, ca) in [
        ("the public roots", None),
        ("another CA", Some("other-ca.pem")),
    ] {
        let attempt = async {
            let mut c = client(&endpoint, &credentials(&dir, ca, None)).await?;
            c.get_server_info(pb::GetServerInfoRequest {}).await?;
            anyhow::Ok(())
        };
        assert!(
            attempt.await.is_err(),
            "a client trusting {what} got through the handshake"
        );
    }
    let plaintext = async {
        let mut c = client(&server.endpoint, &Credentials::default()).await?;
        c.get_server_info(pb::GetServerInfoRequest {}).await?;
        anyhow::Ok(())
    };
    assert!(
        plaintext.await.is_err(),
        "a plaintext client was served by a TLS server"
    );
}

#[tokio::test]
async fn requests_without_a_valid_token_are_unauthenticated_but_health_and_reflection_stay_open() {
    let dir = Scratch::new("tokens");
    let server = Server::start(&["--tokens", &token_file(&dir)]);
    let wrong = "mallory-token-000000000";
    for (what, token) in [("no token", None), ("a wrong token", Some(wrong))] {
        let mut c = client(&server.endpoint, &credentials(&dir, None, token))
            .await
            .unwrap();
        let e = c
            .get_server_info(pb::GetServerInfoRequest {})
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{what}: {e:?}");
        let e = c.create_pack(create(1)).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{what}: {e:?}");
        assert!(
            !e.message().contains(TOKEN_A) && !e.message().contains(wrong),
            "a status repeats a token: {e:?}"
        );
    }
    let mut alice = client(&server.endpoint, &credentials(&dir, None, Some(TOKEN_A)))
        .await
        .unwrap();
    new_pack(&mut alice, 1).await;

    let channel = tonic::transport::Channel::from_shared(server.endpoint.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let health = tonic_health::pb::health_client::HealthClient::new(channel.clone())
        .check(tonic_health::pb::HealthCheckRequest {
            service: "battery.v1.PlantService".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        health.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    use tonic_reflection::pb::v1 as refl;
    let mut reflection = refl::server_reflection_client::ServerReflectionClient::new(channel);
    let request = refl::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(
            refl::server_reflection_request::MessageRequest::ListServices(String::new()),
        ),
    };
    let mut answers = reflection
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .unwrap()
        .into_inner();
    let answer = answers.message().await.unwrap().unwrap();
    let Some(refl::server_reflection_response::MessageResponse::ListServicesResponse(list)) =
        answer.message_response
    else {
        panic!("reflection answered {answer:?}");
    };
    assert!(
        list.service
            .iter()
            .any(|s| s.name == "battery.v1.PlantService"),
        "{list:?}"
    );
}

#[tokio::test]
async fn another_tokens_pack_is_not_found_exactly_like_a_missing_one() {
    let dir = Scratch::new("owner");
    let server = Server::start(&["--tokens", &token_file(&dir)]);
    let mut alice = client(&server.endpoint, &credentials(&dir, None, Some(TOKEN_A)))
        .await
        .unwrap();
    let mut bob = client(&server.endpoint, &credentials(&dir, None, Some(TOKEN_B)))
        .await
        .unwrap();
    let id = new_pack(&mut alice, 2).await;
    let expected = registry::not_found(&id);
    let step = || pb::StepRequest {
        pack_id: id.clone(),
        charge_current_a: vec![10.0, 10.0],
    };
    let check = |what: &str, e: tonic::Status| {
        assert_eq!(e.code(), Code::NotFound, "{what}: {e:?}");
        assert_eq!(
            e.message(),
            expected.message(),
            "{what} tells more than no pack"
        );
    };
    check("step", bob.step(step()).await.unwrap_err());
    check(
        "reset",
        bob.reset_cells(pb::ResetCellsRequest {
            pack_id: id.clone(),
            cells: vec![],
            initial: None,
            ..Default::default()
        })
        .await
        .unwrap_err(),
    );
    check(
        "watch",
        bob.watch_pack(pb::WatchPackRequest {
            pack_id: id.clone(),
        })
        .await
        .unwrap_err(),
    );
    check(
        "delete",
        bob.delete_pack(pb::DeletePackRequest {
            pack_id: id.clone(),
        })
        .await
        .unwrap_err(),
    );
    let mut stream = bob
        .step_stream(tokio_stream::iter([step()]))
        .await
        .unwrap()
        .into_inner();
    check("stream", stream.message().await.unwrap_err());
    // A missing id reads the same, and alice's pack is untouched by all of the above.
    let missing = bob
        .step(pb::StepRequest {
            pack_id: "pack-999999-00000000".into(),
            charge_current_a: vec![10.0],
        })
        .await
        .unwrap_err();
    assert_eq!(missing.code(), Code::NotFound);
    assert_eq!(
        missing.message(),
        registry::not_found("pack-999999-00000000").message()
    );
    let stepped = alice.step(step()).await.unwrap().into_inner();
    assert_eq!(stepped.step, 1);
    alice
        .delete_pack(pb::DeletePackRequest { pack_id: id })
        .await
        .unwrap();
}

#[tokio::test]
async fn quotas_are_resource_exhausted_naming_the_quota() {
    let dir = Scratch::new("quota");
    let server = Server::start(&[
        "--tokens",
        &token_file(&dir),
        "--quota-packs",
        "1",
        "--quota-cells",
        "100",
    ]);
    let mut alice = client(&server.endpoint, &credentials(&dir, None, Some(TOKEN_A)))
        .await
        .unwrap();
    let mut bob = client(&server.endpoint, &credentials(&dir, None, Some(TOKEN_B)))
        .await
        .unwrap();
    // alice: cells=8 packs=2 from her line.
    let first = new_pack(&mut alice, 6).await;
    let e = alice.create_pack(create(3)).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert!(
        e.message()
            .contains("`alice`'s quota of 8 cells (6 in use)"),
        "{e:?}"
    );
    new_pack(&mut alice, 2).await;
    let e = alice.create_pack(create(0)).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert!(e.message().contains("quota of 2 packs"), "{e:?}");
    // bob: the server's --quota-packs 1, and alice's packs do not count against him.
    new_pack(&mut bob, 50).await;
    let e = bob.create_pack(create(1)).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert!(
        e.message()
            .contains("`bob` already holds its quota of 1 packs"),
        "{e:?}"
    );
    // Deleting a pack gives its share back.
    alice
        .delete_pack(pb::DeletePackRequest { pack_id: first })
        .await
        .unwrap();
    new_pack(&mut alice, 6).await;
}

/// Runs `battery-sim serve` with `args`, which must refuse to start; returns its stderr.
fn serve_refused(args: &[&str]) -> String {
    let mut child = Command::new(binary("battery-sim"))
        .arg("serve")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            panic!("serve {args:?} did not refuse to start");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success(), "serve {args:?} exited 0");
    String::from_utf8(out.stderr).unwrap()
}

#[test]
fn a_token_file_others_can_read_is_refused_at_start() {
    let dir = Scratch::new("mode");
    let path = dir.file("tokens", &format!("alice {TOKEN_A}\n"), 0o644);
    let path = path.to_str().unwrap();
    let stderr = serve_refused(&["--addr", "127.0.0.1:0", "--tokens", path]);
    assert!(
        stderr.contains(path) && stderr.contains("mode 0644") && stderr.contains("chmod 600"),
        "{stderr}"
    );
}

#[test]
fn an_open_server_off_loopback_needs_insecure() {
    // 192.0.2.1 (TEST-NET-1) is no address of this machine: the guard is checked before
    // binding, and past the guard binding fails, so nothing listens beyond loopback.
    let stderr = serve_refused(&["--addr", "192.0.2.1:0"]);
    assert!(
        stderr.contains("not loopback") && stderr.contains("--insecure"),
        "{stderr}"
    );
    for past_the_guard in [
        vec!["--addr", "192.0.2.1:0", "--insecure"],
        vec!["--addr", "192.0.2.1:0", "--tokens", "TOKENS"],
    ] {
        let dir = Scratch::new("guard");
        let tokens = token_file(&dir);
        let args: Vec<&str> = past_the_guard
            .iter()
            .map(|a| if *a == "TOKENS" { tokens.as_str() } else { a })
            .collect();
        let stderr = serve_refused(&args);
        assert!(
            stderr.contains("cannot listen on 192.0.2.1:0") && !stderr.contains("not loopback"),
            "{args:?}: {stderr}"
        );
    }
}

fn tls_token_server(dir: &Scratch) -> Server {
    make_pki(dir);
    Server::start(&[
        "--tls-cert",
        &dir.path_str("server.pem"),
        "--tls-key",
        &dir.path_str("server.key"),
        "--tokens",
        &token_file(dir),
    ])
}

#[test]
fn ddpg_agent_trains_over_tls_with_a_token_file_and_refuses_without_one() {
    let dir = Scratch::new("agent");
    let server = tls_token_server(&dir);
    let token = dir.file("agent.token", &format!("{TOKEN_A}\n"), 0o600);
    let run = |extra: &[&str]| {
        Command::new(binary("ddpg-agent"))
            .args(["train", "--endpoint", &https(&server), "--tls-ca"])
            .arg(dir.path("ca.pem"))
            .args(["--episodes", "3", "--cells", "2", "--seed", "1", "--out"])
            .arg(dir.path("run"))
            .args(extra)
            .env("OPENBLAS_NUM_THREADS", "1")
            .env_remove("BATTERY_SIM_TOKEN")
            .output()
            .unwrap()
    };
    let out = run(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "trained without a token");
    assert!(stderr.contains("no token"), "{stderr}");
    let out = run(&["--token-file", token.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "ddpg-agent over TLS failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.path("run/actor.ot").exists());
}

#[test]
fn bench_loads_a_tls_server_with_the_token_from_the_environment() {
    let dir = Scratch::new("bench");
    let server = tls_token_server(&dir);
    let out = Command::new(binary("battery-sim"))
        .args(["bench", "--endpoint", &https(&server), "--tls-ca"])
        .arg(dir.path("ca.pem"))
        .args(["--seconds", "0.5", "--max-steps", "20", "--no-baseline"])
        .env("BATTERY_SIM_TOKEN", TOKEN_B)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bench over TLS failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let json: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert!(json["cell_steps_per_s"].as_f64().unwrap() > 0.0, "{stdout}");
    assert_eq!(json["errors"].as_u64(), Some(0), "{stdout}");
}

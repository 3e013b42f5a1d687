//! The real `ddpg-agent` against the real `battery-sim serve`, on loopback.

use battery_e2e::{binary, Server};
use std::path::PathBuf;
use std::process::Command;

fn scratch_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir =
        std::env::temp_dir().join(format!("battery-e2e-{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn agent(args: &[&str]) -> String {
    let out = Command::new(binary("ddpg-agent"))
        .args(args)
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .expect("run ddpg-agent");
    assert!(
        out.status.success(),
        "ddpg-agent {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn trains_to_a_checkpoint_and_evaluates_it_reproducibly() {
    let server = Server::start(&[]);
    let dir = scratch_dir("train");
    let out = dir.to_str().unwrap();
    agent(&[
        "train",
        "--endpoint",
        &server.endpoint,
        "--episodes",
        "40",
        "--cells",
        "4",
        "--seed",
        "3",
        "--out",
        out,
    ]);
    for file in [
        "actor.ot",
        "critic.ot",
        "metrics.csv",
        "summary.json",
        "config.toml",
        "learning_curves.png",
        "validation.png",
    ] {
        assert!(
            dir.join(file).exists(),
            "{file} missing from the run directory"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    for key in [
        "charge_time_s",
        "test_return",
        "max_voltage_violation_v",
        "max_temp_violation_k",
        "episodes",
        "wall_s",
    ] {
        assert!(
            summary.get(key).is_some(),
            "summary.json lacks {key}: {summary}"
        );
    }
    assert_eq!(summary["episodes"], 40);
    let rows = std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 41, "a header and one row per episode");

    let checkpoint = dir.join("actor.ot");
    let eval = || {
        agent(&[
            "eval",
            "--endpoint",
            &server.endpoint,
            "--checkpoint",
            checkpoint.to_str().unwrap(),
        ])
    };
    let (first, second) = (eval(), eval());
    assert_eq!(first, second, "a noise-free evaluation is deterministic");
    let e: serde_json::Value = serde_json::from_str(first.trim()).unwrap();
    assert!(e["return"].as_f64().unwrap() < 0.0);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn baselines_run_over_the_protocol() {
    let server = Server::start(&[]);
    let gov: serde_json::Value = serde_json::from_str(
        agent(&["baseline", "governor", "--endpoint", &server.endpoint]).trim(),
    )
    .unwrap();
    let cccv: serde_json::Value =
        serde_json::from_str(agent(&["baseline", "cccv", "--endpoint", &server.endpoint]).trim())
            .unwrap();
    assert_eq!(
        gov["max_voltage_violation_v"], 0.0,
        "the governor respects the limit: {gov}"
    );
    let (g, c) = (
        gov["charge_time_s"].as_f64().unwrap(),
        cccv["charge_time_s"].as_f64().unwrap(),
    );
    assert!(
        g > 600.0 && g < 3600.0 && c > 600.0,
        "governor {g} s, cccv {c} s"
    );
}

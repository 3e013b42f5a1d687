//! `ddpg-agent train` with its cells split across several `battery-sim serve` processes:
//! the same run as on one server with per-cell streams (metrics.csv equal on every
//! deterministic column), killed and resumed exactly, and surviving one of its servers
//! killed and started again.

use battery_e2e::{
    assert_restart_run_complete, assert_same_metrics, finish, kill_after_checkpoint, metrics,
    spawn_restart_run, spawn_train, succeeded, Scratch, Server, WALL_TIME_COLUMNS,
};
use std::path::Path;
use std::time::Duration;

/// A short run: 5 cells (3 + 2 on two servers), evaluated every 10 episodes.
const RUN: [&str; 8] = [
    "--episodes",
    "40",
    "--cells",
    "5",
    "--dt",
    "120",
    "--seed",
    "2",
];

/// Trains into `out` against `servers` with `extra` flags; its stderr.
fn train(servers: &[&Server], extra: &[&str], out: &Path) -> String {
    let mut args: Vec<&str> = servers
        .iter()
        .flat_map(|s| ["--endpoint", s.endpoint.as_str()])
        .collect();
    args.extend(RUN);
    args.extend(extra);
    succeeded(&finish(spawn_train(&args, out), Duration::from_secs(120)))
}

/// A counter of a server's metrics text.
fn counter(text: &str, name: &str) -> u64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.trim().parse().ok())
        .unwrap_or_else(|| panic!("no {name} in\n{text}"))
}

#[test]
fn two_servers_give_the_one_server_run_and_resume_exactly() {
    let metrics_flags = ["--metrics-addr", "127.0.0.1:0"];
    let (a, b) = (Server::start(&metrics_flags), Server::start(&metrics_flags));
    let dir = Scratch::new("endpoints");
    let config = dir.file("run.toml", "checkpoint_every = 10\n", 0o644);
    let config = ["--config", config.to_str().unwrap()];

    let one = dir.path("one");
    train(&[&a], &[&config[..], &["--cell-streams"]].concat(), &one);
    let two = dir.path("two");
    let stderr = train(&[&a, &b], &config, &two);
    assert!(
        stderr.contains("per-cell random streams on"),
        "several endpoints turn cell streams on:\n{stderr}"
    );
    assert!(std::fs::read_to_string(two.join("config.toml"))
        .unwrap()
        .contains("cell_streams = true"));
    // Server b stepped a pack of 2 cells (cells 3 and 4), and nothing else.
    let b_text = b.scrape();
    let b_steps = counter(&b_text, "battery_sim_steps_total");
    let b_cell_steps = counter(
        &b_text,
        "battery_sim_owner_cell_steps_total{owner=\"anonymous\"}",
    );
    assert!(b_steps > 10, "server b stepped {b_steps} times");
    assert_eq!(b_cell_steps, 2 * b_steps, "2 cells per step on server b");
    assert_same_metrics(&one, &two, "one server against two");
    assert_eq!(metrics(&two).1.len(), 40);

    // The two-server run killed once it has checkpointed at 20 episodes, then resumed.
    let split = dir.path("split");
    let mut args: Vec<&str> = vec!["--endpoint", &a.endpoint, "--endpoint", &b.endpoint];
    args.extend(RUN);
    args.extend(config);
    let at_kill = kill_after_checkpoint(&args, &split, 20, Duration::from_secs(120));
    assert!(at_kill < 40, "killed after its last episode ({at_kill})");
    args.push("--resume");
    let stderr = succeeded(&finish(
        spawn_train(&args, &split),
        Duration::from_secs(120),
    ));
    assert!(stderr.contains("resumed at episode"), "{stderr}");
    assert_same_metrics(&one, &split, &format!("two servers, resumed at {at_kill}"));

    // Without per-cell streams one server draws otherwise: the comparison above can fail.
    let single_stream = dir.path("single-stream");
    train(&[&a], &config, &single_stream);
    let (header, expected) = metrics(&one);
    let (_, got) = metrics(&single_stream);
    let deterministic: Vec<usize> = (0..header.len())
        .filter(|&c| !WALL_TIME_COLUMNS.contains(&header[c].as_str()))
        .collect();
    let differ = expected
        .iter()
        .zip(&got)
        .filter(|(e, g)| deterministic.iter().any(|&c| e[c] != g[c]))
        .count();
    assert!(differ > 30, "only {differ} of 40 rows differ");
}

#[test]
fn a_run_over_two_servers_survives_one_of_them_killed_and_started_again() {
    let (a, b) = (Server::start(&[]), Server::start(&[]));
    let b_addr = b.addr.clone();
    let dir = Scratch::new("endpoints-restart");
    let out = dir.path("run");
    let child = spawn_restart_run(&[&a.endpoint, &b.endpoint], &out, Duration::from_secs(90));
    let b_endpoint = b.endpoint.clone();
    drop(b); // SIGKILL: its stream breaks, its pack vanishes with the process
    std::thread::sleep(Duration::from_millis(500));
    let _b_again = Server::start_at(&b_addr, &[]);
    let stderr = succeeded(&finish(child, Duration::from_secs(120)));
    assert!(
        stderr.contains(&format!("lost the plant server at {b_endpoint}"))
            && stderr.contains("reconnected after"),
        "the loss of server b and the reconnection not logged:\n{stderr}"
    );
    // Every pack is created again, on both servers: every unit's open episode is cut.
    assert_restart_run_complete(&out);
}

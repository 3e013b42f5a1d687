//! `ddpg-agent train` across interruptions: killed and resumed from its checkpoint, it
//! writes the uninterrupted run's metrics bit for bit; with its server killed and started
//! again mid-run, it reconnects, drops the cut episodes and completes.

use battery_e2e::{
    assert_restart_run_complete, assert_same_metrics, finish, json, kill_after_checkpoint, metrics,
    scratch_dir, spawn_restart_run, spawn_train, succeeded, Server,
};
use std::path::Path;
use std::time::Duration;

/// Runs `config` (TOML) on `cells` cells for 60 episodes whole, and again killed once it
/// has checkpointed at 30 episodes or more and resumed; the two must write the same
/// metrics and summary.
fn killed_and_resumed_matches_the_whole_run(name: &str, config_toml: &str, cells: &str) {
    let server = Server::start(&[]);
    let dir = scratch_dir(name);
    let config = dir.join("run.toml");
    std::fs::write(&config, config_toml).unwrap();
    let args = [
        "--endpoint",
        &server.endpoint,
        "--config",
        config.to_str().unwrap(),
        "--episodes",
        "60",
        "--cells",
        cells,
        "--dt",
        "120",
        "--seed",
        "1",
    ];
    let whole = dir.join("whole");
    succeeded(&finish(spawn_train(&args, &whole), Duration::from_secs(60)));

    // The same run, killed once it has checkpointed at 30 episodes or more.
    let split = dir.join("split");
    let at_kill = kill_after_checkpoint(&args, &split, 30, Duration::from_secs(60));
    assert!(at_kill < 60, "killed after its last episode ({at_kill})");
    let mut resume = args.to_vec();
    resume.push("--resume");
    succeeded(&finish(
        spawn_train(&resume, &split),
        Duration::from_secs(60),
    ));

    assert_eq!(
        metrics(&split).1.len(),
        60,
        "one row per episode, none repeated"
    );
    assert_same_metrics(&whole, &split, &format!("resumed at {at_kill}"));
    // The per-start scores of every evaluation likewise: none repeated, none lost.
    let evaluations = |d: &Path| std::fs::read_to_string(d.join("evaluations.csv")).unwrap();
    assert_eq!(
        evaluations(&split),
        evaluations(&whole),
        "evaluations.csv (resumed at {at_kill})"
    );
    assert_eq!(evaluations(&whole).lines().count(), 1 + 6 * 5);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_run_killed_and_resumed_writes_the_uninterrupted_runs_metrics_bit_for_bit() {
    killed_and_resumed_matches_the_whole_run("resume", "checkpoint_every = 10\n", "4");
}

/// TD3's delayed policy updates and target smoothing: the update count that decides which
/// updates move the actor, and the generator of the smoothing noise, are in the checkpoint
/// too. With the count lost, a run resumed at an odd count moves the actor on the other
/// updates: 3 cells make 3 updates a step, so the count at a checkpoint can be odd (with 4
/// it never is). With the noise from libtorch's unsaved RNG every target after resume
/// differs.
#[test]
fn a_td3_run_killed_and_resumed_writes_the_uninterrupted_runs_metrics_bit_for_bit() {
    killed_and_resumed_matches_the_whole_run(
        "resume-td3",
        "checkpoint_every = 10\n[learner]\npolicy_delay = 2\ntarget_noise_std = 0.2\n",
        "3",
    );
}

#[test]
fn a_run_survives_its_server_killed_and_started_again() {
    let first = Server::start(&[]);
    let addr = first.addr.clone();
    let dir = scratch_dir("restart");
    let out = dir.join("run");
    let child = spawn_restart_run(&[&first.endpoint], &out, Duration::from_secs(60));
    drop(first); // SIGKILL: open streams break, packs vanish with the process
    std::thread::sleep(Duration::from_millis(500));
    let _second = Server::start_at(&addr, &[]);
    let stderr = succeeded(&finish(child, Duration::from_secs(90)));
    assert!(
        stderr.contains("lost the plant server") && stderr.contains("reconnected after"),
        "reconnection not logged:\n{stderr}"
    );

    assert_restart_run_complete(&out);
    // The policy after 100 episodes of this seed, uninterrupted, charges in 26 min without
    // exceeding a limit; the governor takes 20. A run whose replay buffer or learner were
    // damaged by the restart collapses to no current (the step cap, 240 min) or breaks
    // the voltage limit; 2x the governor and 10 mV leave room for the perturbed history.
    let summary = json(&out.join("summary.json"));
    let governor_s = json(&out.join("baselines.json"))[1]["charge_time_s"]
        .as_f64()
        .unwrap();
    let charge_s = summary["charge_time_s"].as_f64().unwrap_or(f64::INFINITY);
    assert!(
        charge_s <= 2.0 * governor_s,
        "validation charge {charge_s} s against the governor's {governor_s} s: {summary}"
    );
    assert!(
        summary["max_voltage_violation_v"].as_f64().unwrap() <= 0.01,
        "{summary}"
    );
    assert!(
        summary["max_temp_violation_k"].as_f64().unwrap() <= 1.0,
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

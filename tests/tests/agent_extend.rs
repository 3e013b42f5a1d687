//! A finished run extended: `train --episodes N` and then `train --resume --episodes M`
//! (M > N) into the same directory write the metrics, evaluations and summary of a run
//! given M episodes from the start, every column but the wall time. The end of a run is a
//! checkpoint (the state before its last step, which a longer run would have taken whole,
//! and before its end-of-run evaluation and selection), so there is nothing to undo.

mod agent_cli;

use agent_cli::events::{assert_events_match_metrics, events, only_run, same, scalars, COST_TAGS};
use battery_e2e::{
    assert_same_metrics, finish, metrics, scratch_dir, spawn_train, succeeded, Server,
};
use std::path::Path;
use std::time::Duration;

/// Trains `config` (TOML) on `cells` cells for `longer` episodes whole, and for `first`
/// episodes then resumed to `longer`; the two must write the same records.
fn extended_matches_the_longer_run(
    name: &str,
    config_toml: &str,
    cells: &str,
    first: usize,
    longer: usize,
) {
    let server = Server::start(&[]);
    let dir = scratch_dir(name);
    let config = dir.join("run.toml");
    std::fs::write(&config, config_toml).unwrap();
    let args = |episodes: &str| -> Vec<String> {
        [
            "--endpoint",
            &server.endpoint,
            "--config",
            config.to_str().unwrap(),
            "--episodes",
            episodes,
            "--cells",
            cells,
            "--dt",
            "120",
            "--seed",
            "2",
        ]
        .map(String::from)
        .to_vec()
    };
    let run = |args: Vec<String>, out: &Path| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        succeeded(&finish(spawn_train(&args, out), Duration::from_secs(120)))
    };
    let whole = dir.join("whole");
    run(args(&longer.to_string()), &whole);
    let extended = dir.join("extended");
    run(args(&first.to_string()), &extended);
    assert_eq!(metrics(&extended).1.len(), first, "the first part's rows");
    let mut resume = args(&longer.to_string());
    resume.push("--resume".into());
    let stderr = run(resume, &extended);
    assert!(stderr.contains("resumed at episode"), "{stderr}");

    assert_eq!(
        metrics(&extended).1.len(),
        longer,
        "one row per episode, none repeated"
    );
    assert_same_metrics(
        &whole,
        &extended,
        &format!("{first} episodes extended to {longer}"),
    );
    let evaluations = |d: &Path| std::fs::read_to_string(d.join("evaluations.csv")).unwrap();
    assert_eq!(
        evaluations(&extended),
        evaluations(&whole),
        "evaluations.csv"
    );
    let selected = |d: &Path| std::fs::read_to_string(d.join("policy/selected.json")).unwrap();
    assert_eq!(selected(&extended), selected(&whole), "the selected policy");
    // TensorBoard: the first part's end (its last rows, its end evaluation and text) was
    // written after the checkpoint and is cut away on resume; nothing is there twice, and
    // every scalar but the measured costs is the longer run's.
    if let (Some(a), Some(b)) = (events(&whole), events(&extended)) {
        assert_events_match_metrics(only_run(&b), &extended);
        let (mut a, mut b) = (scalars(only_run(&a)), scalars(only_run(&b)));
        for tag in COST_TAGS {
            a.remove(tag);
            b.remove(tag);
        }
        for (tag, points) in &a {
            let same_points = points.len() == b[tag].len()
                && points
                    .iter()
                    .zip(&b[tag])
                    .all(|(p, q)| p.0 == q.0 && same(p.1, q.1));
            assert!(
                same_points,
                "{tag}: the extended run's against the longer run's"
            );
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_60_episode_run_resumed_to_120_writes_the_120_episode_runs_metrics() {
    // The defaults: no checkpoint falls inside the 60 episodes (checkpoint_every = 100).
    extended_matches_the_longer_run("extend", "", "4", 60, 120);
}

/// An end that is no evaluation episode (65: the run's end evaluates, a longer run does
/// not), inside a run with checkpoints every 10 episodes, TD3's delayed updates (3 cells:
/// the update count at a checkpoint can be odd) and its target smoothing noise.
#[test]
fn a_run_ended_between_evaluations_extends_as_the_longer_run() {
    extended_matches_the_longer_run(
        "extend-td3",
        "checkpoint_every = 10\n[learner]\npolicy_delay = 2\ntarget_noise_std = 0.2\n",
        "3",
        65,
        120,
    );
}

//! `ddpg-agent eval` of a run's networks, for every observation mode: the selected policy
//! (`RUN/policy/actor.ot`, `RUN` itself, and `policy/` copied out of the run) evaluates to
//! what the run's `validation.json` says of it, and the latest networks (`RUN/actor.ot`) to
//! what `summary.json` says of them; and every way a checkpoint can be wrong fails with a
//! line that names the cause and the fix, never a libtorch backtrace.

mod agent_cli;

use agent_cli::{agent, agent_fails, eval_fails, eval_json};
use battery_e2e::{json, Scratch, Server};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Trains `dir/name` for a few episodes on 2 units with `flags`; returns the run directory.
fn train(server: &Server, dir: &Scratch, name: &str, flags: &[&str]) -> PathBuf {
    let out = dir.path(name);
    let mut args = vec![
        "train",
        "--endpoint",
        server.endpoint.as_str(),
        "--episodes",
        "3",
        "--cells",
        "2",
        "--seed",
        "4",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(flags);
    agent(&args);
    out
}

/// Asserts that eval's JSON `e` gives the validation charge time and return `expected`
/// (null for a charge that missed the target).
fn assert_evaluates_to(e: &Value, charge_time_s: &Value, test_return: &Value, what: &str) {
    assert_eq!(
        &e["charge_time_s"], charge_time_s,
        "{what}: charge time, {e}"
    );
    assert_eq!(&e["test_return"], test_return, "{what}: return, {e}");
    assert!(test_return.as_f64().is_some(), "{what}: no return");
}

/// Trains a run with `flags` and evaluates its networks every way they can be named.
fn evaluates_as_the_run_recorded(name: &str, flags: &[&str]) {
    let server = Server::start(&[]);
    let dir = Scratch::new(name);
    let run = train(&server, &dir, "run", flags);
    let validation = json(&run.join("validation.json"));
    let (charge, ret) = (&validation["charge_time_s"], &validation["returns"][0]);
    let policy = run.join("policy");
    let outside = dir.path("copied-policy");
    std::fs::create_dir_all(&outside).unwrap();
    for entry in std::fs::read_dir(&policy).unwrap() {
        let file = entry.unwrap().path();
        std::fs::copy(&file, outside.join(file.file_name().unwrap())).unwrap();
    }
    for (checkpoint, what) in [
        (policy.join("actor.ot"), "RUN/policy/actor.ot"),
        (run.clone(), "RUN"),
        (policy.clone(), "RUN/policy"),
        (outside.join("actor.ot"), "policy/ copied out of the run"),
    ] {
        let e = eval_json(&server.endpoint, &checkpoint, &[]);
        assert_evaluates_to(&e, charge, ret, &format!("{name}: {what}"));
    }
    let summary = json(&run.join("summary.json"));
    let e = eval_json(&server.endpoint, &run.join("actor.ot"), &[]);
    assert_evaluates_to(
        &e,
        &summary["last_charge_time_s"],
        &summary["last_test_return"],
        &format!("{name}: RUN/actor.ot"),
    );
    // A flag that leaves the inputs alone overrides the run's setting: the aged cell.
    let aged = eval_json(&server.endpoint, &run, &["--cell", "aged"]);
    assert!(aged["test_return"].as_f64().is_some(), "{name}: {aged}");
}

#[test]
fn eval_of_a_reduced_state_run() {
    evaluates_as_the_run_recorded("eval-reduced", &[]);
}

#[test]
fn eval_of_an_outputs_run() {
    evaluates_as_the_run_recorded("eval-outputs", &["--obs", "outputs"]);
}

#[test]
fn eval_of_a_full_state_run() {
    evaluates_as_the_run_recorded("eval-full", &["--obs", "full"]);
}

/// An observed ambient adds an input (and the run's plating limit comes along).
const AMBIENT: [&str; 4] = [
    "--ambient-k-range",
    "283.15,313.15",
    "--plating-limit-v",
    "0",
];

#[test]
fn eval_of_a_reduced_state_run_with_an_observed_ambient() {
    evaluates_as_the_run_recorded("eval-reduced-ambient", &AMBIENT);
}

#[test]
fn eval_of_an_outputs_run_with_an_observed_ambient() {
    let flags = [&["--obs", "outputs"][..], &AMBIENT].concat();
    evaluates_as_the_run_recorded("eval-outputs-ambient", &flags);
}

#[test]
fn eval_of_a_full_state_run_with_an_observed_ambient() {
    let flags = [&["--obs", "full"][..], &AMBIENT].concat();
    evaluates_as_the_run_recorded("eval-full-ambient", &flags);
}

#[test]
fn eval_of_a_series_string_run() {
    evaluates_as_the_run_recorded(
        "eval-series",
        &["--obs", "outputs", "--series", "3", "--heat-spread", "0.05"],
    );
}

/// Asserts that `err` holds every one of `parts`.
fn says(err: &str, parts: &[&str]) {
    for part in parts {
        assert!(err.contains(part), "{part:?} missing from:\n{err}");
    }
    assert!(err.lines().count() <= 2, "more than two lines:\n{err}");
}

/// Copies `file` alone into a new directory `dir/name`; returns the copy.
fn alone(dir: &Scratch, name: &str, file: &Path) -> PathBuf {
    let to = dir.path(name);
    std::fs::create_dir_all(&to).unwrap();
    let copy = to.join(file.file_name().unwrap());
    std::fs::copy(file, &copy).unwrap();
    copy
}

#[test]
fn a_wrong_checkpoint_gets_one_clear_line() {
    let server = Server::start(&[]);
    let dir = Scratch::new("eval-errors");
    let full = train(&server, &dir, "full", &["--obs", "full"]);
    let reduced = train(&server, &dir, "reduced", &[]);
    let endpoint = server.endpoint.as_str();
    let eval = |checkpoint: &Path, extra: &[&str]| eval_fails(endpoint, checkpoint, extra);

    let err = eval(&dir.path("nowhere/actor.ot"), &[]);
    says(
        &err,
        &["no such file", "nowhere/actor.ot", "RUN/policy/actor.ot"],
    );
    let text = dir.file("notes.ot", "not a network\n", 0o644);
    says(&eval(&text, &[]), &["notes.ot is not a network checkpoint"]);
    // An archive's magic and nothing else: libtorch's own reader refuses it.
    let broken = dir.file("broken.ot", "PK\u{3}\u{4} and no more", 0o644);
    says(
        &eval(&broken, &[]),
        &["broken.ot is not a readable network checkpoint"],
    );

    // Another observation mode, by flag: both sizes, the run's mode, the flag to drop.
    let err = eval(&full.join("policy/actor.ot"), &["--obs", "reduced"]);
    says(
        &err,
        &[
            "was trained with obs = full (61 inputs",
            "--obs reduced gives 2 inputs",
            "drop it",
        ],
    );
    let ambient = train(&server, &dir, "ambient", &AMBIENT);
    let plain = dir.file("plain.toml", "plating_limit_v = 0.0\n", 0o644);
    let err = eval(
        &ambient.join("policy/actor.ot"),
        &["--config", plain.to_str().unwrap()],
    );
    says(
        &err,
        &[
            "the ambient observed",
            "(3 inputs",
            "plain.toml gives 2 inputs",
        ],
    );
    let err = eval(
        &reduced.join("actor.ot"),
        &["--series", "2", "--obs", "outputs"],
    );
    says(
        &err,
        &["obs = reduced (2 inputs", "--obs outputs gives 4 inputs"],
    );

    // Another network size.
    let big = dir.file("big.toml", "[learner]\nactor_hidden = [64, 64]\n", 0o644);
    let err = eval(
        &reduced.join("policy"),
        &["--config", big.to_str().unwrap()],
    );
    says(
        &err,
        &[
            "actor layers [20, 20]",
            "[64, 64]",
            "keep the run's learner sizes",
        ],
    );

    // Networks without their run: no configuration, or one that does not fit them.
    let lone = alone(&dir, "lone", &full.join("policy/actor.ot"));
    says(
        &eval(&lone, &[]),
        &["no configuration for the networks in", "--config FILE"],
    );
    let err = eval(&lone, &["--config", plain.to_str().unwrap()]);
    says(
        &err,
        &[
            "takes 61 inputs per observation (obs = full",
            "gives 2 (obs = reduced)",
        ],
    );
    let lone_reduced = alone(&dir, "lone-reduced", &reduced.join("actor.ot"));
    let err = eval(&lone_reduced, &["--config", big.to_str().unwrap()]);
    says(&err, &["first hidden layer of 20", "has 64"]);
    // A configuration beside the networks that is not theirs.
    std::fs::write(lone.with_file_name("config.toml"), "obs = \"outputs\"\n").unwrap();
    says(
        &eval(&lone, &[]),
        &["takes 61 inputs", "gives 3 (obs = outputs)"],
    );
    std::fs::write(lone.with_file_name("config.toml"), "obs = \"sideways\"\n").unwrap();
    says(&eval(&lone, &[]), &["bad config"]);

    // Run directories without networks or without a configuration.
    let empty = dir.path("empty");
    std::fs::create_dir_all(&empty).unwrap();
    says(&eval(&empty, &[]), &["holds no networks"]);
    let bare = dir.path("bare");
    std::fs::create_dir_all(bare.join("policy")).unwrap();
    std::fs::copy(full.join("policy/actor.ot"), bare.join("policy/actor.ot")).unwrap();
    says(
        &eval(&bare, &[]),
        &["no configuration for the networks in", "bare/policy"],
    );

    // train --init-from: the same checks, before anything is created.
    let train_from = |from: &Path, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--endpoint",
            endpoint,
            "--episodes",
            "3",
            "--init-from",
            from.to_str().unwrap(),
            "--out",
        ];
        let out = dir.path_str("from");
        args.push(&out);
        args.extend(extra);
        agent_fails(&args)
    };
    let err = train_from(&full, &["--obs", "reduced"]);
    says(
        &err,
        &["obs = full (61 inputs", "--obs reduced gives 2 inputs"],
    );
    says(
        &train_from(&dir.path("no-run"), &[]),
        &["no such run directory"],
    );
    says(
        &train_from(&bare, &[]),
        &["no configuration for the networks in"],
    );
    // ... and --resume of a finished run to fewer episodes than its last checkpoint holds
    // (the state before its last step).
    let at = json(&reduced.join("resume.json"))["episodes"]
        .as_u64()
        .unwrap();
    assert!(at >= 2, "the run's last checkpoint is at episode {at}");
    let fewer = (at - 1).to_string();
    let out = reduced.to_str().unwrap();
    let err = agent_fails(&[
        "train",
        "--endpoint",
        endpoint,
        "--episodes",
        &fewer,
        "--resume",
        "--out",
        out,
    ]);
    says(
        &err,
        &[
            &format!("the checkpoint is at episode {at}"),
            "resume with --episodes",
        ],
    );
}

#[test]
fn train_init_from_takes_the_runs_configuration() {
    // A full-state run trained on from: --obs is not needed (it once meant a libtorch
    // backtrace), and the new run records the configuration it inherited.
    let server = Server::start(&[]);
    let dir = Scratch::new("init-from");
    let full = train(&server, &dir, "full", &["--obs", "full"]);
    let on = train(
        &server,
        &dir,
        "aged",
        &["--cell", "aged", "--init-from", full.to_str().unwrap()],
    );
    let config = std::fs::read_to_string(on.join("config.toml")).unwrap();
    assert!(
        config.contains("obs = \"full\"") && config.contains("cell = \"aged\""),
        "{config}"
    );
}

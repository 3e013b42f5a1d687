//! The real `ddpg-agent` against the real `battery-sim serve`, on loopback.

mod agent_cli;

use agent_cli::events::{assert_events_match_metrics, events, only_run};
use agent_cli::{agent, agent_fails, eval};
use battery_e2e::{scratch_dir, Server};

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
        "policy/actor.ot",
        "policy/selected.json",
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

    let selected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("policy/selected.json")).unwrap())
            .unwrap();
    assert_eq!(summary["policy_episode"], selected["episode"], "{selected}");

    // The selected policy, evaluated alone from the validation start, is the one the
    // summary reports: same plant, same start, no noise, so the same return to round-off.
    let checkpoint = dir.join("policy/actor.ot");
    let eval = || eval(&server.endpoint, &checkpoint, &[]);
    let (first, second) = (eval(), eval());
    assert_eq!(first, second, "a noise-free evaluation is deterministic");
    let e: serde_json::Value = serde_json::from_str(first.trim()).unwrap();
    assert!(e["test_return"].as_f64().unwrap() < 0.0, "{e}");
    let reported = summary["test_return"].as_f64().unwrap();
    assert!(
        (e["test_return"].as_f64().unwrap() - reported).abs() < 1e-9,
        "eval {e} vs summary {summary}"
    );
    let governor = e["governor_charge_time_s"].as_f64().unwrap();
    assert!(governor > 600.0 && governor < 3600.0, "{e}");
    for key in [
        "charge_time_s",
        "max_voltage_violation_v",
        "max_temp_violation_k",
        "max_plating_violation_v",
    ] {
        assert!(e.get(key).is_some(), "eval's JSON line lacks {key}: {e}");
    }
    // TensorBoard, as `tensorboard --logdir RUN` reads it: the run's metrics.
    assert!(dir
        .join("tensorboard/events.out.tfevents.ddpg-agent")
        .exists());
    if let Some(events) = events(&dir) {
        assert_events_match_metrics(only_run(&events), &dir);
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn plating_and_ambient_flags_reach_the_plant_and_the_records() {
    let server = Server::start(&[]);
    let dir = scratch_dir("limits");
    let out = dir.to_str().unwrap();
    let common = [
        "--endpoint",
        server.endpoint.as_str(),
        "--plating-limit-v",
        "0",
        "--ambient-k-range",
        "283.15,313.15",
    ];
    let mut args = vec!["train", "--episodes", "20", "--cells", "4", "--out", out];
    args.extend(common);
    agent(&args);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(
        summary["max_plating_violation_v"].as_f64().is_some(),
        "{summary}"
    );
    let header = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert!(header
        .lines()
        .next()
        .unwrap()
        .contains("max_plating_violation_v"));
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(
        config.contains("plating_limit_v = 0.0") && config.contains("ambient_k_range"),
        "{config}"
    );

    // Each evaluation scores the validation start at the plant's 25 °C and 16 held-out
    // starts, 4 OCVs at each of the midpoints of four equal parts of 10-40 °C, in a pack of
    // each ambient: the selection sees the range the policy trains over.
    let mut evaluations = csv::Reader::from_path(dir.join("evaluations.csv")).unwrap();
    let ambient = evaluations
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "ambient_k")
        .unwrap();
    let rows: Vec<csv::StringRecord> = evaluations.records().map(|r| r.unwrap()).collect();
    assert_eq!(
        rows.len(),
        2 * 17,
        "20 episodes: 2 evaluations of 17 starts"
    );
    let ambients_c: Vec<f64> = rows[..17]
        .iter()
        .map(|r| r[ambient].parse::<f64>().unwrap() - 273.15)
        .collect();
    let expected_c = [25.0].into_iter().chain(
        [13.75, 21.25, 28.75, 36.25]
            .into_iter()
            .flat_map(|c| [c; 4]),
    );
    for (k, c) in ambients_c.iter().zip(expected_c) {
        assert!((k - c).abs() < 1e-9, "{ambients_c:?}");
    }
    let validation: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("validation.json")).unwrap())
            .unwrap();
    assert_eq!(validation["returns"].as_array().unwrap().len(), 17);

    // eval takes the run's config (ambient observed, plating limit) from beside the checkpoint.
    let checkpoint = dir.join("actor.ot");
    let eval = eval(&server.endpoint, &checkpoint, &["--ambient-k", "308.15"]);
    let e: serde_json::Value = serde_json::from_str(eval.trim()).unwrap();
    assert!(e["max_plating_violation_v"].as_f64().unwrap() >= 0.0, "{e}");
    // The plating-aware governor at 35 °C from SOC 0.3 still charges.
    let g = e["governor_charge_time_s"].as_f64().unwrap();
    assert!(g > 600.0 && g < 3600.0, "{e}");

    for (flag, value, named) in [
        ("--plating-limit-v", "2", "plating_limit_v"),
        ("--plating-limit-v", "NaN", "plating_limit_v"),
        ("--ambient-k-range", "320,300", "ambient_k_range"),
        ("--ambient-k-range", "100,300", "ambient_k_range"),
    ] {
        let err = agent_fails(&[
            "train",
            "--endpoint",
            &server.endpoint,
            flag,
            value,
            "--out",
            out,
        ]);
        assert!(err.contains(named), "{flag} {value}: {err}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_small_study_writes_every_figure_and_table() {
    let server = Server::start(&[]);
    let dir = scratch_dir("study");
    let out = dir.to_str().unwrap();
    agent(&[
        "experiment",
        "--endpoint",
        &server.endpoint,
        "--seeds",
        "2",
        "--episodes",
        "20",
        "--aged-episodes",
        "10",
        "--cells",
        "4",
        "--jobs",
        "2",
        "--scenarios",
        "plating,ambient",
        "--scenario-seeds",
        "1",
        "--out",
        out,
    ]);
    for file in [
        "report.md",
        "plating_curves.png",
        "plating_validation.png",
        "ambient_curves.png",
        "ambient_validation.png",
        "ambient-reduced-seed0/ambient_evals.json",
        "fresh_curves.png",
        "aged_curves.png",
        "validation_fresh.png",
        "validation_aged.png",
        "timing.json",
        "config.toml",
    ] {
        assert!(dir.join(file).exists(), "{file} missing from the study");
    }
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for section in [
        "| validation charge time, min |",
        "| fresh policy on the aged cell: return |",
        "| charge time aged / fresh |",
        "## Does the full-state network adapt faster?",
        "| full-seed1 |",
        "### plating",
        "### ambient",
        "| seed | 10 °C | 25 °C | 35 °C | 40 °C | all on target |",
        "| plating-reduced-seed0 |",
    ] {
        assert!(
            report.contains(section),
            "report.md lacks {section}:\n{report}"
        );
    }
    // `tensorboard --logdir STUDY` shows every run of every trial, each its metrics.
    if let Some(events) = events(&dir) {
        let runs = events.as_object().unwrap();
        let expected: std::collections::BTreeSet<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.join("metrics.csv").exists())
            .map(|p| format!("{}/tensorboard", p.file_name().unwrap().to_str().unwrap()))
            .collect();
        assert_eq!(expected.len(), 10, "{expected:?}");
        assert_eq!(
            runs.keys()
                .cloned()
                .collect::<std::collections::BTreeSet<_>>(),
            expected
        );
        for (name, run) in runs {
            assert_events_match_metrics(run, &dir.join(name.trim_end_matches("/tensorboard")));
        }
    }
    // A missing run is named, not drawn as an empty band.
    std::fs::remove_dir_all(dir.join("full-seed1-aged")).unwrap();
    let err = agent_fails(&["report", out]);
    assert!(err.contains("full-seed1-aged"), "{err}");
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

/// Full state on the aged cell from a fresh checkpoint: the collapse to no current that the
/// paper's DDPG showed (return -24, the step cap, at 16 of 20 evaluations for seed 0 with
/// one critic) must not come back. With clipped double Q the same run sat at the cap for 2
/// of 20 evaluations and ended charging. The other cause found, the actor's pre-tanh output
/// drifting past saturation, is caught by the learner's unit test of its bound.
#[test]
fn full_state_adaptation_to_the_aged_cell_does_not_collapse() {
    let server = Server::start(&[]);
    let dir = scratch_dir("collapse");
    let (fresh, aged) = (dir.join("fresh"), dir.join("aged"));
    let run = |extra: &[&str], out: &std::path::Path| {
        let mut args = vec![
            "train",
            "--endpoint",
            server.endpoint.as_str(),
            "--obs",
            "full",
        ];
        args.extend_from_slice(extra);
        args.extend(["--seed", "0", "--out", out.to_str().unwrap()]);
        agent(&args);
    };
    run(&["--episodes", "1000"], &fresh);
    run(
        &[
            "--cell",
            "aged",
            "--episodes",
            "200",
            "--init-from",
            fresh.to_str().unwrap(),
        ],
        &aged,
    );
    let mut r = csv::Reader::from_path(aged.join("metrics.csv")).unwrap();
    let headers = r.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (episode, test_return) = (col("episode"), col("test_return"));
    let evaluations: Vec<f64> = r
        .records()
        .map(|rec| rec.unwrap())
        .filter(|rec| rec[episode].parse::<usize>().unwrap() % 10 == 0)
        .map(|rec| rec[test_return].parse().unwrap())
        .collect();
    assert_eq!(evaluations.len(), 20);
    // The step cap costs 240 steps x -0.1; an idle policy's test return is -24.
    let idle = evaluations.iter().filter(|&&t| t <= -23.9).count();
    assert!(
        idle <= 5,
        "idle at {idle} of 20 evaluations: {evaluations:?}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(aged.join("summary.json")).unwrap()).unwrap();
    assert!(
        summary["charge_time_s"].as_f64().is_some(),
        "the adapted policy does not charge: {summary}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn series_flags_reach_the_plant_and_eval_reports_the_string_governor() {
    let server = Server::start(&[]);
    let dir = scratch_dir("series");
    let out = dir.to_str().unwrap();
    let spread = [
        "--series",
        "4",
        "--diffusivity-spread",
        "0.05",
        "--heat-spread",
        "0.05",
        "--film-resistance-spread-ohm-m2",
        "0.005",
    ];
    let mut args = vec![
        "train",
        "--endpoint",
        &server.endpoint,
        "--episodes",
        "10",
        "--cells",
        "2",
        "--out",
        out,
    ];
    args.extend(spread);
    agent(&args);
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(
        config.contains("series = 4") && config.contains("heat_spread = 0.05"),
        "{config}"
    );
    let checkpoint = dir.join("actor.ot");
    let eval = eval(&server.endpoint, &checkpoint, &[]);
    let e: serde_json::Value = serde_json::from_str(eval.trim()).unwrap();
    assert_eq!(e["series"], 4, "{e}");
    let g = e["string_governor_charge_time_s"].as_f64().unwrap();
    let one = e["governor_charge_time_s"].as_f64().unwrap();
    assert!(
        g >= one && g < 3600.0,
        "the string's worst cell is no faster: {e}"
    );
    assert!(e["voltage_margin_v"].as_f64().is_some(), "{e}");
    let err = agent_fails(&[
        "train",
        "--endpoint",
        &server.endpoint,
        "--series",
        "4",
        "--obs",
        "full",
        "--out",
        out,
    ]);
    assert!(err.contains("BMS view"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

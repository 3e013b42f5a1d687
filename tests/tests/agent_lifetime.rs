//! `ddpg-agent train` on cells that age: the lifetime flags reach the plant's packs (the
//! side reactions, the cycle between episodes, the reward's price on lithium lost), the
//! full observation carries the degradation states, and a run lives through its cycles.

use battery_e2e::{finish, metrics, scratch_dir, spawn_train, succeeded, Server};
use std::path::Path;
use std::time::Duration;

#[test]
fn a_run_on_ageing_cells_prices_the_lithium_they_lose() {
    let server = Server::start(&[]);
    let dir = scratch_dir("agent-lifetime");
    let base = [
        "--endpoint",
        &server.endpoint,
        "--episodes",
        "8",
        "--cells",
        "2",
        "--dt",
        "120",
        "--seed",
        "3",
        "--obs",
        "full",
        "--degradation",
        "sei,plating",
        "--acceleration",
        "100",
    ];
    let run = |extra: &[&str], out: &Path| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        succeeded(&finish(spawn_train(&args, out), Duration::from_secs(180)))
    };
    let (free, priced) = (dir.join("free"), dir.join("priced"));
    run(&[], &free);
    run(&["--lithium-loss-weight-per-ah", "-1e3"], &priced);
    let config = std::fs::read_to_string(priced.join("config.toml")).unwrap();
    assert!(config.contains("[lifetime]"), "{config}");
    assert!(config.contains("on_reset = \"cycle\""), "{config}");
    let (header, a) = metrics(&free);
    let (_, b) = metrics(&priced);
    assert_eq!((a.len(), b.len()), (8, 8));
    let column = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (ret, time) = (column("train_return"), column("train_charge_time_s"));
    // The first episode's actions are the same (same seed, no update yet): its return
    // differs by the price of the lithium it lost, and only by that.
    assert_eq!(a[0][time], b[0][time]);
    let (ra, rb): (f64, f64) = (a[0][ret].parse().unwrap(), b[0][ret].parse().unwrap());
    assert!(rb < ra, "priced {rb} against free {ra}");
}

/// `ddpg-agent lifetime` with a small plan on `endpoint` into `out`.
fn lifetime(endpoint: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    let child = std::process::Command::new(battery_e2e::binary("ddpg-agent"))
        .args([
            "lifetime",
            "--endpoint",
            endpoint,
            "--cycles",
            "3",
            "--seeds",
            "1",
        ])
        .args([
            "--episodes",
            "6",
            "--cells",
            "2",
            "--dt",
            "120",
            "--weights=0,-1000",
        ])
        .args([
            "--ambient-k",
            "298.15",
            "--test-cells",
            "2",
            "--cccv-c-rates",
            "1",
        ])
        .args([
            "--plating-margins-v",
            "0.02",
            "--acceleration",
            "100",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start ddpg-agent lifetime");
    finish(child, Duration::from_secs(300))
}

#[test]
fn the_lifetime_benchmark_writes_its_table_and_the_same_seeds_give_the_same_table() {
    let server = Server::start(&[]);
    let dir = scratch_dir("agent-lifetime-benchmark");
    let (a, b) = (dir.join("a"), dir.join("b"));
    succeeded(&lifetime(&server.endpoint, &a, &[]));
    let table = std::fs::read_to_string(a.join("lifetime.csv")).unwrap();
    let mut lines = table.lines();
    assert!(lines.next().unwrap().starts_with(
        "protocol,seed,mean_charge_time_s,capacity_retention,max_voltage_violation_v,\
         max_temp_violation_k,max_plating_violation_v,"
    ));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let names: Vec<&str> = rows.iter().map(|r| r[0]).collect();
    assert_eq!(
        names,
        [
            "cccv-1c",
            "governor",
            "governor-plating-0.02v",
            "ddpg-w0",
            "ddpg-w0+bms",
            "ddpg-w-1000",
            "ddpg-w-1000+bms"
        ]
    );
    for r in &rows {
        let num = |k: usize| r[k].parse::<f64>().unwrap();
        // Every protocol charged its cells three times, and at 100x physics they lost a
        // measurable share of their capacity.
        assert!(num(2) > 60.0 && num(2) < 4.0 * 3600.0, "{r:?}");
        assert!(num(3) > 0.9 && num(3) < 1.0 - 1e-4, "{r:?}");
        assert_eq!(r[14], "3", "cycles: {r:?}");
    }
    // The model-based protocols keep V (to the CV hold's 1e-6 V), T and, for the
    // governor with a margin, plating.
    for r in &rows[..3] {
        assert!(r[4].parse::<f64>().unwrap() < 1e-5 && r[5] == "0", "{r:?}");
    }
    // Under the BMS's current limit a policy (however briefly trained) breaks neither V
    // nor T at any step: the limit cuts the current to what keeps both.
    for r in rows.iter().filter(|r| r[0].ends_with("+bms")) {
        assert!(r[4] == "0" && r[5] == "0", "{r:?}");
    }
    assert!(std::fs::metadata(a.join("pareto.png")).unwrap().len() > 10_000);
    let report = std::fs::read_to_string(a.join("lifetime.md")).unwrap();
    assert!(report.contains("Fastest model-based protocol"), "{report}");
    // `report` redraws it from the table alone.
    std::fs::remove_file(a.join("lifetime.md")).unwrap();
    let redraw = std::process::Command::new(battery_e2e::binary("ddpg-agent"))
        .arg("report")
        .arg(&a)
        .output()
        .unwrap();
    succeeded(&redraw);
    assert_eq!(
        std::fs::read_to_string(a.join("lifetime.md")).unwrap(),
        report
    );
    // The same seeds give the same table: trained again from scratch elsewhere, and
    // reused where the runs are already trained.
    succeeded(&lifetime(&server.endpoint, &b, &[]));
    assert_eq!(
        std::fs::read_to_string(b.join("lifetime.csv")).unwrap(),
        table
    );
    succeeded(&lifetime(&server.endpoint, &a, &[]));
    assert_eq!(
        std::fs::read_to_string(a.join("lifetime.csv")).unwrap(),
        table
    );
    // Trained under the BMS's limit (the committed benchmark's mode), a policy is cycled
    // only under it, and keeps V and T there too.
    let bms = dir.join("bms");
    succeeded(&lifetime(&server.endpoint, &bms, &["--bms-current-limit"]));
    let bms_table = std::fs::read_to_string(bms.join("lifetime.csv")).unwrap();
    let bms_rows: Vec<Vec<&str>> = bms_table
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let learned: Vec<&str> = bms_rows[3..].iter().map(|r| r[0]).collect();
    assert_eq!(learned, ["ddpg-w0+bms", "ddpg-w-1000+bms"]);
    for r in &bms_rows[3..] {
        assert!(r[4] == "0" && r[5] == "0", "{r:?}");
    }
    // The model-based rows do not depend on how the policies trained.
    assert_eq!(bms_rows[..3], rows[..3]);
    // A run of another configuration in the way is refused, not overwritten.
    let other = lifetime(&server.endpoint, &a, &["--heat-spread", "0.2"]);
    assert!(!other.status.success());
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert!(stderr.contains("another configuration"), "{stderr}");
    // A price that pays for losing lithium, or a weight named twice, is refused by name.
    for (weights, why) in [("--weights=1", "<= 0"), ("--weights=-1000", "twice")] {
        let bad = lifetime(&server.endpoint, &dir.join("c"), &[weights]);
        let stderr = String::from_utf8_lossy(&bad.stderr);
        assert!(
            !bad.status.success() && stderr.contains("--weights") && stderr.contains(why),
            "{stderr}"
        );
    }
}

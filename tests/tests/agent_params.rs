//! `ddpg-agent train --params FILE`: the agent sends the cell with every pack request and
//! builds its own copy from it. The built-in set's own TOML file is the built-in cell to the
//! bit, so a run on it must write the records of a run on the built-in set; the same cell
//! as BPX (its OCPs tabulated, so not the same bits) trains; a file that is not a cell is
//! refused before anything starts.

use battery_e2e::{
    assert_same_metrics, binary, finish, scratch_dir, spawn_train, succeeded, Server,
};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[test]
fn a_run_on_a_cell_file_trains_on_that_cell() {
    let server = Server::start(&[]);
    let dir = scratch_dir("agent-params");
    let cell = dir.join("nmc-pouch.json");
    let export = Command::new(binary("battery-sim"))
        .args(["params", "export", "--format", "bpx", "--out"])
        .arg(&cell)
        .output()
        .unwrap();
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let base = [
        "--endpoint",
        &server.endpoint,
        "--episodes",
        "12",
        "--cells",
        "2",
        "--dt",
        "120",
        "--seed",
        "5",
    ];
    let run = |extra: &[&str], out: &Path| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        succeeded(&finish(spawn_train(&args, out), Duration::from_secs(120)))
    };
    let builtin = dir.join("builtin");
    run(&[], &builtin);
    let toml = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/params/nmc-pouch.toml");
    let from_toml = dir.join("from-toml");
    run(&["--params", toml.to_str().unwrap()], &from_toml);
    assert_same_metrics(
        &builtin,
        &from_toml,
        "the built-in cell against its own file",
    );
    let config = std::fs::read_to_string(from_toml.join("config.toml")).unwrap();
    assert!(config.contains("params = "), "{config}");
    let from_bpx = dir.join("from-bpx");
    run(
        &["--params", cell.to_str().unwrap(), "--model-form", "paper"],
        &from_bpx,
    );
    assert!(from_bpx.join("summary.json").is_file());

    let not_a_cell = dir.join("bad.json");
    std::fs::write(&not_a_cell, "{\"Header\": {}}").unwrap();
    let out = Command::new(binary("ddpg-agent"))
        .args([
            "train",
            "--endpoint",
            &server.endpoint,
            "--episodes",
            "1",
            "--params",
        ])
        .arg(&not_a_cell)
        .arg("--out")
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("Header") || stderr.contains("BPX"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

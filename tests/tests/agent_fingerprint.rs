//! The same seed gives the same run on any x86-64 machine with AVX2 and FMA: 100 episodes
//! of seed 3, reduced and full state, write exactly the committed `metrics.csv` rows
//! (`tests/data/fingerprint/`, every column but the wall time), also with OpenBLAS and
//! libtorch told to take other kernels than this CPU's (the agent pins its own, see
//! `agent/src/kernels.rs`). CI's machines differ from run to run, so this is where the
//! promise can fail.
//!
//! After a change that is meant to change the numbers, write the files again with
//! `BATTERY_SIM_WRITE_FINGERPRINT=1 cargo test --release --test agent_fingerprint` and say
//! why in the commit.

use battery_e2e::{metrics, Scratch, Server, WALL_TIME_COLUMNS};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Kernel choices that differ from this CPU's own: OpenBLAS's Sandy Bridge table (AVX, no
/// FMA) and ATen's baseline (no vector) copies; without the pin they change the run.
const OTHER_KERNELS: [(&str, &str); 2] = [
    ("OPENBLAS_CORETYPE", "SANDYBRIDGE"),
    ("ATEN_CPU_CAPABILITY", "default"),
];

/// The committed rows of `obs`'s run.
fn committed(obs: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("data/fingerprint/{obs}-seed3-100.csv"))
}

/// metrics.csv of `dir` as text without the wall-time columns.
fn rows_without_wall_time(dir: &Path) -> String {
    let (header, rows) = metrics(dir);
    let keep: Vec<usize> = (0..header.len())
        .filter(|&c| !WALL_TIME_COLUMNS.contains(&header[c].as_str()))
        .collect();
    std::iter::once(&header)
        .chain(&rows)
        .map(|row| {
            keep.iter()
                .map(|&c| row[c].as_str())
                .collect::<Vec<_>>()
                .join(",")
                + "\n"
        })
        .collect()
}

/// Trains 100 episodes of seed 3 with `--obs obs` under the environment `env`; checks the
/// rows against the committed ones and that the agent pinned its kernels.
fn fingerprint(obs: &str, env: &[(&str, &str)]) {
    let server = Server::start(&[]);
    let dir = Scratch::new(&format!("fingerprint-{obs}-{}", env.len()));
    let out = dir.path("run");
    let output = Command::new(battery_e2e::binary("ddpg-agent"))
        .args(["train", "--endpoint", &server.endpoint, "--obs", obs])
        .args(["--episodes", "100", "--seed", "3", "--out"])
        .arg(&out)
        .env("OPENBLAS_NUM_THREADS", "1")
        .envs(env.iter().copied())
        .output()
        .expect("run ddpg-agent");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "train failed:\n{stderr}");
    assert!(
        !stderr.contains("may differ on another CPU"),
        "the agent could not pin its kernels:\n{stderr}"
    );
    let got = rows_without_wall_time(&out);
    let file = committed(obs);
    if std::env::var_os("BATTERY_SIM_WRITE_FINGERPRINT").is_some() {
        std::fs::create_dir_all(file.parent().unwrap()).unwrap();
        std::fs::write(&file, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&file).unwrap();
    let header: Vec<&str> = want.lines().next().unwrap().split(',').collect();
    for (k, (w, g)) in want.lines().zip(got.lines()).enumerate() {
        if w != g {
            let columns: Vec<&str> = w
                .split(',')
                .zip(g.split(','))
                .zip(&header)
                .filter(|((a, b), _)| a != b)
                .map(|(_, name)| *name)
                .collect();
            panic!(
                "{obs} with {env:?}: metrics.csv parts from {} at line {} (episode {}) in \
                 {columns:?}:\n  committed {w}\n  this run  {g}",
                file.display(),
                k + 1,
                g.split(',').next().unwrap_or("?")
            );
        }
    }
    assert_eq!(want.lines().count(), got.lines().count(), "{obs}: rows");
}

#[test]
fn a_reduced_state_run_is_the_committed_one() {
    fingerprint("reduced", &[]);
}

#[test]
fn a_reduced_state_run_is_the_committed_one_on_other_kernels() {
    fingerprint("reduced", &OTHER_KERNELS);
}

#[test]
fn a_full_state_run_is_the_committed_one_on_other_kernels() {
    fingerprint("full", &OTHER_KERNELS);
}

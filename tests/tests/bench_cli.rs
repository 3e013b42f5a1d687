//! `battery-sim bench --in-process`: the real binary, checked for what it reports, never for
//! how fast (figures belong in docs/performance.md, not in assertions).

use battery_e2e::binary;
use std::process::Command;

fn last_json_line(stdout: &[u8]) -> serde_json::Value {
    let text = String::from_utf8_lossy(stdout);
    let line = text.lines().last().expect("bench prints something");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"))
}

#[test]
fn in_process_bench_reports_every_stepper_and_their_ratios() {
    let out = Command::new(binary("battery-sim"))
        .args(["bench", "--in-process", "--cells", "9", "--dt", "30"])
        .args(["--seconds", "0.5"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = last_json_line(&out.stdout);
    let number = |k: &str| j[k].as_f64().unwrap_or_else(|| panic!("no {k} in {j}"));
    let (vector, scalar) = (number("cell_s_per_s"), number("scalar_cell_s_per_s"));
    assert!(vector > 0.0 && scalar > 0.0 && vector.is_finite() && scalar.is_finite());
    assert!((number("ratio") - vector / scalar).abs() < 1e-3 * vector / scalar + 1e-3);
    assert!(number("threads") >= 1.0);
    assert_eq!(number("cells"), 9.0);
    // The vector stepper's baseline copy beside the one this CPU runs.
    let baseline = number("baseline_cell_s_per_s");
    assert!(baseline > 0.0 && baseline.is_finite());
    assert!((number("isa_ratio") - vector / baseline).abs() < 1e-3 * vector / baseline + 1e-3);
    assert!(
        ["avx2", "baseline"].contains(&j["isa"].as_str().unwrap_or("")),
        "{j}"
    );
}

/// Runs `battery-sim` with `args`, expects it to fail, and returns its standard error.
fn failure_of(args: &[&str]) -> String {
    let out = Command::new(binary("battery-sim"))
        .args(args)
        .output()
        .unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bench_needs_an_endpoint_unless_in_process() {
    let err = failure_of(&["bench", "--cells", "1"]);
    assert!(err.contains("--endpoint"), "{err}");
}

#[test]
fn in_process_bench_rejects_a_bad_control_step() {
    let err = failure_of(&["bench", "--in-process", "--dt=-1"]);
    assert!(err.contains("--dt"), "{err}");
}

//! `battery-sim cycle` as a script calls it: the CSV's columns, one row per cycle and cell,
//! ageing that accumulates, the summary line, and flags refused by name.

use battery_e2e::{binary, scratch_dir};
use std::process::Command;

fn cycle(args: &[&str]) -> std::process::Output {
    Command::new(binary("battery-sim"))
        .arg("cycle")
        .args(args)
        .output()
        .expect("battery-sim runs")
}

#[test]
fn cycles_write_one_row_per_cycle_and_cell_and_the_cell_ages() {
    let dir = scratch_dir("cycle-ages");
    let csv = dir.join("cycles.csv");
    let png = dir.join("cycles.png");
    let out = cycle(&[
        "--charge",
        "cccv",
        "--cycles",
        "6",
        "--cells",
        "3",
        "--degradation",
        "sei,plating",
        "--acceleration",
        "50",
        "--diffusivity-spread",
        "0.05",
        "--out",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("3 cells, 18 cycles run"), "{stdout}");
    assert!(stdout.contains("accelerated 50x"), "{stdout}");
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header[..8],
        [
            "cycle",
            "cell",
            "capacity_ah",
            "charge_time_s",
            "lli_sei_ah",
            "lli_plating_ah",
            "resistance_ohm",
            "max_temp_k"
        ]
    );
    assert_eq!(header[15], "ocv_capacity_ah");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 18);
    for cell in 0..3 {
        let mine: Vec<&Vec<f64>> = rows.iter().filter(|r| r[1] == cell as f64).collect();
        assert_eq!(mine.len(), 6);
        for pair in mine.windows(2) {
            assert_eq!(pair[1][0], pair[0][0] + 1.0, "cycles in order");
            assert!(pair[1][4] > pair[0][4], "SEI lithium grows: {pair:?}");
            assert!(pair[1][6] > pair[0][6], "resistance grows: {pair:?}");
            assert!(
                pair[1][15] < pair[0][15],
                "the OCV capacity falls: {pair:?}"
            );
        }
        assert!(mine.iter().all(|r| r.iter().all(|v| v.is_finite())));
        assert!(mine.iter().all(|r| r[2] > 10.0 && r[7] > 290.0));
        // A discharge at a current delivers less than the capacity at a vanishing one.
        assert!(mine.iter().all(|r| r[2] < r[15]), "{mine:?}");
    }
}

#[test]
fn without_degradation_nothing_ages_and_bad_flags_are_named() {
    let dir = scratch_dir("cycle-flags");
    let csv = dir.join("cycles.csv");
    let out = cycle(&[
        "--charge",
        "cc",
        "--cycles",
        "2",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let last: Vec<f64> = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!((last[4], last[5]), (0.0, 0.0));
    for (flag, value) in [
        ("--until-capacity", "1.5"),
        ("--discharge-c-rate", "0"),
        ("--ambient-k", "100"),
        ("--acceleration", "0"),
    ] {
        let out = cycle(&[
            "--charge",
            "cc",
            flag,
            value,
            "--out",
            csv.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains(flag), "{flag}: {err}");
    }
}

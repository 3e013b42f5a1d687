//! The study's report, `report.md` and its figures, drawn from the run directories alone,
//! so that `ddpg-agent report DIR` redraws it and fails on any run that is missing; one
//! function per section.

use crate::config::{ObsMode, TrainConfig, CONFIG_FILE};
use crate::plots::{self, mean_ci};
use crate::run::records::EpisodeRow;
use crate::study::runs::{
    aged_name, git_commit, num, read_json, run_name, seeds_named, trajectory, Run, Timing,
    FRESH_ON_AGED, NO_TEMP_VIOLATION_K, NO_VOLTAGE_VIOLATION_V, VARIANTS,
};
use crate::study::scenarios;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;

/// Writes `report.md` and its figures from the run directories under `out`.
pub fn write_report(out: &Path) -> Result<()> {
    let study = Study::read(out)?;
    draw_figures(out, &study)?;
    let mut md = String::new();
    introduction(&mut md, &study)?;
    fresh_cell(&mut md, &study)?;
    aged_cell(&mut md, &study)?;
    adaptation_targets(&mut md, &study)?;
    adaptation_speed(&mut md, &study)?;
    scenarios::write_sections(&mut md, out)?;
    if let Some(lifetime) =
        crate::lifetime::report::study_section(&out.join("lifetime"), "lifetime")?
    {
        md.push_str(&lifetime);
    }
    cost(&mut md, study.timing.as_ref())?;
    configuration(&mut md, &study.base)?;
    std::fs::write(out.join("report.md"), md).context("cannot write report.md")?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}

/// What the report is drawn from: per variant (in the order of [`VARIANTS`]) and seed, the
/// fresh runs, each fresh policy's evaluation on the aged cell, and the adaptation runs.
struct Study {
    /// The study's `config.toml`: every fresh-cell run's settings.
    base: TrainConfig,
    /// `timing.json`, when the study wrote one.
    timing: Option<Timing>,
    seeds: Vec<u64>,
    fresh: Vec<Vec<Run>>,
    before: Vec<Vec<Value>>,
    aged: Vec<Vec<Run>>,
}

impl Study {
    /// Reads the study directory `out`, failing by name on anything missing.
    fn read(out: &Path) -> Result<Self> {
        let base = TrainConfig::from_file(&out.join(CONFIG_FILE))?;
        let timing: Option<Timing> = std::fs::read_to_string(out.join("timing.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        let seeds = seeds_present(out)?;
        let mut fresh = Vec::new();
        let mut aged = Vec::new();
        let mut before = Vec::new();
        for obs in VARIANTS {
            let runs: Vec<Run> = seeds
                .iter()
                .map(|&s| Run::read(&out.join(run_name(obs, s))))
                .collect::<Result<_>>()?;
            let adapted: Vec<Run> = seeds
                .iter()
                .map(|&s| Run::read(&out.join(aged_name(obs, s))))
                .collect::<Result<_>>()?;
            let evals: Vec<Value> = seeds
                .iter()
                .map(|&s| read_json(&out.join(run_name(obs, s)).join(FRESH_ON_AGED)))
                .collect::<Result<_>>()?;
            fresh.push(runs);
            aged.push(adapted);
            before.push(evals);
        }
        Ok(Self {
            base,
            timing,
            seeds,
            fresh,
            before,
            aged,
        })
    }
}

/// The seeds with a run directory of the first variant; the report needs every other
/// directory for the same seeds and says which is missing.
fn seeds_present(out: &Path) -> Result<Vec<u64>> {
    let prefix = format!("{:?}-seed", VARIANTS[0]).to_lowercase();
    let seeds = seeds_named(out, &prefix)?;
    if seeds.is_empty() {
        bail!(
            "no runs in {}: expected {prefix}0 and the others",
            out.display()
        );
    }
    Ok(seeds)
}

/// A variant's name in figures and tables.
fn label(obs: ObsMode) -> String {
    format!("{obs:?} state").to_lowercase()
}

/// The learning curves of both variants on the fresh and the aged cell, and the validation
/// charges of seed 0's policies beside the governor's.
fn draw_figures(out: &Path, study: &Study) -> Result<()> {
    let (seeds, fresh, before, aged) = (&study.seeds, &study.fresh, &study.before, &study.aged);
    let curves = |runs: &[Vec<Run>]| -> Vec<(String, Vec<Vec<EpisodeRow>>)> {
        VARIANTS
            .iter()
            .zip(runs)
            .map(|(&obs, rs)| (label(obs), rs.iter().map(|r| r.rows.clone()).collect()))
            .collect()
    };
    let n = seeds.len();
    plots::learning_curves_png(
        &out.join("fresh_curves.png"),
        &format!("Fresh cell: mean and 95 % band over {n} seeds"),
        &view(&curves(fresh)),
    )?;
    plots::learning_curves_png(
        &out.join("aged_curves.png"),
        &format!("Aged cell, trained on from the fresh checkpoints: {n} seeds"),
        &view(&curves(aged)),
    )?;
    let limits = crate::experiment::default_limits();
    let traj = |v: &Value| trajectory(v);
    let fresh_traces: Vec<(String, Vec<[f64; 5]>)> = vec![
        (
            format!("{}, seed {}", label(VARIANTS[0]), seeds[0]),
            traj(&fresh[0][0].validation),
        ),
        (
            format!("{}, seed {}", label(VARIANTS[1]), seeds[0]),
            traj(&fresh[1][0].validation),
        ),
        ("governor (model-based)".into(), traj(&fresh[0][0].governor)),
    ];
    let aged_traces: Vec<(String, Vec<[f64; 5]>)> = vec![
        (
            format!("{}: fresh policy", label(VARIANTS[0])),
            traj(&before[0][0]),
        ),
        (
            format!("{}: adapted", label(VARIANTS[0])),
            traj(&aged[0][0].validation),
        ),
        (
            format!("{}: fresh policy", label(VARIANTS[1])),
            traj(&before[1][0]),
        ),
        (
            format!("{}: adapted", label(VARIANTS[1])),
            traj(&aged[1][0].validation),
        ),
        (
            "governor on the aged cell".into(),
            traj(&aged[0][0].governor),
        ),
    ];
    for (file, title, traces) in [
        (
            "validation_fresh.png",
            "Validation charge, fresh cell (3.6 V, 27 °C)",
            &fresh_traces,
        ),
        (
            "validation_aged.png",
            "Validation charge, aged cell: fresh vs adapted policy",
            &aged_traces,
        ),
    ] {
        let runs: Vec<(&str, &[[f64; 5]])> = traces
            .iter()
            .map(|(l, t)| (l.as_str(), t.as_slice()))
            .collect();
        plots::validation_png(&out.join(file), title, &runs, limits)?;
    }
    Ok(())
}

/// The title, where the report comes from, and what the study ran.
fn introduction(md: &mut String, study: &Study) -> Result<()> {
    let (base, timing, seeds, aged) = (&study.base, &study.timing, &study.seeds, &study.aged);
    let n = seeds.len();
    md.push_str("# The paper's study: full vs reduced state, and adaptation to ageing\n\n");
    let commit = timing.as_ref().map_or_else(
        || "unknown (no timing.json)".to_string(),
        |t| t.commit.clone(),
    );
    writeln!(
        md,
        "Made by `bash scripts/study.sh` (see the README) from commit `{commit}`; this report drawn by `ddpg-agent report` at commit `{}`.",
        git_commit()
    )?;
    writeln!(
        md,
        "{n} seeds per variant ({}); {} episodes on the fresh cell, {} on the aged cell \
         (`aged` preset: film resistance 0.02 Ohm m^2 per electrode, heat generation x2.5), \
         starting from each fresh run's policy, with {} gradient updates per transition \
         collected there and exploration noise {} (on the fresh cell: {} update and noise {}, \
         the paper's; see docs/adaptation-variants.md). Means with 95 % Student-t intervals over seeds.",
        seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        base.episodes,
        aged[0][0].rows.last().map_or(0, |r| r.episode),
        base.adaptation.updates_per_transition,
        base.adaptation.noise,
        base.updates_per_transition,
        base.noise,
    )?;
    writeln!(
        md,
        "Each run reports the policy of the evaluation that did best on the {} held-out \
         evaluation starts (within the limits first, then the higher mean return; the \
         validation start takes no part in the choice); the learning curves show every \
         evaluation.\n",
        base.eval_random_cells
    )?;
    Ok(())
}

/// The fresh cell: its figures, and its table over seeds beside the paper's values.
fn fresh_cell(md: &mut String, study: &Study) -> Result<()> {
    let fresh = &study.fresh;
    writeln!(
        md,
        "## Fresh cell\n\n![fresh-cell learning curves](fresh_curves.png)\n"
    )?;
    writeln!(md, "![validation charge](validation_fresh.png)\n")?;
    table_head(md, ["reduced state (SOC, T)", "full state (61)"])?;
    for (name, f, digits, paper) in FRESH_TABLE {
        let values = [0, 1].map(|k| fresh[k].iter().map(f).collect());
        table_row(md, name, values, digits, paper);
    }
    Ok(())
}

/// The aged cell: its figures, the fresh policies on it, and the adapted policies, over
/// seeds beside the paper's values.
fn aged_cell(md: &mut String, study: &Study) -> Result<()> {
    let (fresh, before, aged) = (&study.fresh, &study.before, &study.aged);
    let n = study.seeds.len();
    writeln!(
        md,
        "\n## Aged cell\n\n![adaptation learning curves](aged_curves.png)\n"
    )?;
    writeln!(md, "![validation on the aged cell](validation_aged.png)\n")?;
    table_head(md, ["reduced state", "full state"])?;
    let first_return = |v: &Value| {
        v["returns"]
            .get(0)
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN)
    };
    let mv = |v: &Value| num(v, "max_voltage_violation_v") * 1e3;
    let tk = |v: &Value| num(v, "max_temp_violation_k");
    for (name, f, paper) in [
        (
            "fresh policy on the aged cell: return",
            &first_return as &dyn Fn(&Value) -> f64,
            ("-81.78", "-82.16"),
        ),
        ("fresh policy: largest V excess, mV", &mv, ("> 0", "> 0")),
        ("fresh policy: largest T excess, K", &tk, ("> 0", "> 0")),
    ] {
        let values = [0, 1].map(|k| before[k].iter().map(f).collect());
        table_row(md, name, values, 1, paper);
    }
    for (name, f, digits, paper) in ADAPTED_TABLE {
        let values = [0, 1].map(|k| (0..n).map(|s| f(&aged[k][s], &fresh[k][s])).collect());
        table_row(md, name, values, digits, paper);
    }
    Ok(())
}

/// A row of a table beside the paper's values: the statistic, how it is read off the runs
/// (`F`), its digits, and the paper's values for the reduced and the full state.
type TableRow<F> = (&'static str, F, usize, (&'static str, &'static str));

/// A statistic of a run.
type RunStat = fn(&Run) -> f64;

/// A statistic of an adaptation run, beside the fresh run it started from.
type AdaptedStat = fn(&Run, &Run) -> f64;

/// The fresh cell's table: each statistic of a run, its digits, and the paper's values.
#[rustfmt::skip]
const FRESH_TABLE: [TableRow<RunStat>; 8] = [
    ("training return, last 100 episodes", |r| r.converged_train_return(100), 2, ("about -10", "about -10")),
    ("testing return, final (5 starts)", |r| num(&r.summary, "mean_test_return"), 2, ("about -5", "about -5")),
    ("validation return", |r| num(&r.summary, "test_return"), 2, ("-5.38", "-4.69")),
    ("validation charge time, min", |r| num(&r.summary, "charge_time_s") / 60.0, 1, ("about 40", "about 40")),
    ("governor, min", |r| num(&r.governor, "charge_time_s") / 60.0, 1, ("", "")),
    ("largest V excess over the 5 starts, mV", |r| num(&r.summary, "max_voltage_violation_v") * 1e3, 2, ("0", "0")),
    ("largest T excess over the 5 starts, K", |r| num(&r.summary, "max_temp_violation_k"), 2, ("0", "0")),
    ("cost of one update, ms", |r| num(&r.summary, "update_ms"), 2, ("", "")),
];

/// The adapted policies' table: each statistic of an adaptation run (beside its fresh run),
/// its digits, and the paper's values.
#[rustfmt::skip]
const ADAPTED_TABLE: [TableRow<AdaptedStat>; 6] = [
    ("adapted: validation return", |aged, _| num(&aged.summary, "test_return"), 2, ("-7.79", "-8.19")),
    ("adapted: validation charge time, min", |aged, _| num(&aged.summary, "charge_time_s") / 60.0, 1, ("about 70", "about 70")),
    ("governor on the aged cell, min", |aged, _| num(&aged.governor, "charge_time_s") / 60.0, 1, ("", "")),
    ("charge time aged / fresh",
        |aged, fresh| num(&aged.summary, "charge_time_s") / num(&fresh.summary, "charge_time_s"),
        2, ("about 1.56 (70/45)", "about 1.56")),
    ("adapted: largest V excess, mV", |aged, _| num(&aged.summary, "max_voltage_violation_v") * 1e3, 2, ("0", "0")),
    ("adapted: largest T excess, K", |aged, _| num(&aged.summary, "max_temp_violation_k"), 2, ("0", "0")),
];

/// Per seed, the adapted policy against the aged cell's governor, and how many seeds meet
/// the target.
fn adaptation_targets(md: &mut String, study: &Study) -> Result<()> {
    let (seeds, aged) = (&study.seeds, &study.aged);
    let n = seeds.len();
    writeln!(md, "\nPer seed, adapted policy against the aged cell's governor (target: no violation at validation, charge within 1.25x):\n")?;
    writeln!(md, "| variant | seed | policy of episode | adapted charge, min | governor, min | ratio | V excess, mV | T excess, K | meets target |")?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|")?;
    let mut met = [0usize; 2];
    for k in 0..2 {
        for (s, run) in aged[k].iter().enumerate() {
            let t = num(&run.summary, "charge_time_s");
            let g = num(&run.governor, "charge_time_s");
            let (v, temp) = (
                num(&run.validation, "max_voltage_violation_v"),
                num(&run.validation, "max_temp_violation_k"),
            );
            let ok = t.is_finite()
                && t <= 1.25 * g
                && v <= NO_VOLTAGE_VIOLATION_V
                && temp <= NO_TEMP_VIOLATION_K;
            met[k] += ok as usize;
            writeln!(
                md,
                "| {} | {} | {} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {} |",
                label(VARIANTS[k]),
                seeds[s],
                num(&run.summary, "policy_episode"),
                t / 60.0,
                g / 60.0,
                t / g,
                v * 1e3,
                temp,
                if ok { "yes" } else { "**no**" }
            )?;
        }
    }
    writeln!(
        md,
        "\n{} of {n} reduced-state seeds and {} of {n} full-state seeds meet it.\n",
        met[0], met[1]
    )?;
    Ok(())
}

/// Whether the full-state network adapts faster: episodes until each adapted return
/// settles, per seed and over seeds, and the verdict.
fn adaptation_speed(md: &mut String, study: &Study) -> Result<()> {
    let aged = &study.aged;
    writeln!(md, "## Does the full-state network adapt faster?\n")?;
    writeln!(md, "Measure: the training episode on the aged cell from which the testing return stays within 10 % of its final value with no violation (1 mV, 0.1 K) at every later evaluation; a seed whose final policy violates a limit or does not charge has no value (n/a).\n")?;
    let settle: Vec<Vec<f64>> = aged
        .iter()
        .map(|rs| {
            rs.iter()
                .map(|r| episodes_to_settle(&r.rows, 0.1))
                .collect()
        })
        .collect();
    writeln!(md, "| variant | per seed | mean ± 95 % |")?;
    writeln!(md, "|---|---|---|")?;
    for k in 0..2 {
        let per: Vec<String> = settle[k]
            .iter()
            .map(|x| {
                if x.is_finite() {
                    format!("{x:.0}")
                } else {
                    "n/a".into()
                }
            })
            .collect();
        writeln!(
            md,
            "| {} | {} | {} |",
            label(VARIANTS[k]),
            per.join(", "),
            pm(&settle[k], 0)
        )?;
    }
    let verdict = match (mean_ci(&settle[0]), mean_ci(&settle[1]), intervals_separate(&settle[0], &settle[1])) {
        (Some((mr, _)), Some((mf, _)), Some(sep)) => format!(
            "The full-state network settles {} on average ({mf:.0} against {mr:.0} episodes); the intervals {}.",
            if mf < mr { "sooner" } else { "later" },
            if sep { "separate, so the difference stands at 95 %" } else { "overlap, so these seeds do not tell the two apart" }
        ),
        _ => "Too few settled seeds to compare.".into(),
    };
    writeln!(md, "{verdict}\n")?;
    Ok(())
}

/// The study's wall time, and every trial's (nothing without `timing.json`).
fn cost(md: &mut String, timing: Option<&Timing>) -> Result<()> {
    writeln!(md, "## Cost\n")?;
    if let Some(t) = timing {
        let paper = t.paper_s.filter(|&p| p < t.total_s).map_or(String::new(), |p| {
            format!(" ({:.1} min until the paper's trials had finished; the scenarios were queued after them and overlap the last of them)", p / 60.0)
        });
        let place = t.cluster_nodes.map_or_else(
            || "on this machine, one `battery-sim serve` for all".to_string(),
            |n| {
                let nodes = if n == 1 { "node" } else { "nodes" };
                format!("on a Ray cluster of {n} {nodes}, one `battery-sim serve` per node")
            },
        );
        writeln!(
            md,
            "{} trials at a time {place}: {:.1} min in all{paper}.\n",
            t.jobs,
            t.total_s / 60.0
        )?;
        writeln!(
            md,
            "| trial (a paper trial is a fresh run, its evaluation on the aged cell and its adaptation) | wall, s |"
        )?;
        writeln!(md, "|---|---|")?;
        for (name, w) in &t.trials {
            writeln!(md, "| {name} | {w:.0} |")?;
        }
    }
    Ok(())
}

/// How to read the figures, and the configuration of every fresh-cell run.
fn configuration(md: &mut String, base: &TrainConfig) -> Result<()> {
    writeln!(md, "\nBands in the figures are clipped to each quantity's range (returns <= 0, violations and times >= 0): a t-interval over a few seeds of a bounded quantity can otherwise cross its bound. Charge-time points average the seeds that reached the target at that evaluation. No point is drawn before a run's first evaluation.\n")?;
    writeln!(md, "## Configuration (every fresh-cell run; the aged runs differ in `cell`, `episodes` and what `[adaptation]` sets)\n\n```toml\n{}```", toml::to_string_pretty(base)?)?;
    Ok(())
}

/// Episodes until the testing return stays within `band` (relative) of its final value with
/// no violation from then on; NaN when the final policy violates a limit or does not charge
/// (a policy that settles at no current has not adapted).
pub fn episodes_to_settle(rows: &[EpisodeRow], band: f64) -> f64 {
    let Some(last) = rows.last() else {
        return f64::NAN;
    };
    let settled = |r: &EpisodeRow| {
        (r.test_return - last.test_return).abs() <= band * last.test_return.abs()
            && r.max_voltage_violation_v <= NO_VOLTAGE_VIOLATION_V
            && r.max_temp_violation_k <= NO_TEMP_VIOLATION_K
    };
    if !settled(last) || !last.charge_time_s.is_finite() {
        return f64::NAN;
    }
    let first_settled = rows.iter().rposition(|r| !settled(r)).map_or(0, |k| k + 1);
    rows[first_settled].episode as f64
}

/// The head of a table over seeds, a column per variant (`variants`), beside the paper's values.
fn table_head(md: &mut String, variants: [&str; 2]) -> Result<()> {
    let [reduced, full] = variants;
    writeln!(
        md,
        "| | {reduced} | {full} | paper, reduced | paper, full |"
    )?;
    writeln!(md, "|---|---|---|---|---|")?;
    Ok(())
}

/// One table row: a statistic over seeds for each variant, beside the paper's values.
fn table_row(
    md: &mut String,
    name: &str,
    values: [Vec<f64>; 2],
    digits: usize,
    paper: (&str, &str),
) {
    let _ = writeln!(
        md,
        "| {name} | {} | {} | {} | {} |",
        pm(&values[0], digits),
        pm(&values[1], digits),
        paper.0,
        paper.1
    );
}

fn view(c: &[(String, Vec<Vec<EpisodeRow>>)]) -> Vec<(&str, Vec<Vec<EpisodeRow>>)> {
    c.iter().map(|(l, r)| (l.as_str(), r.clone())).collect()
}

/// "m ± h" over seeds (95 % Student t), or "n/a".
fn pm(xs: &[f64], digits: usize) -> String {
    match mean_ci(xs) {
        None => "n/a".into(),
        Some((m, _)) if xs.iter().filter(|x| x.is_finite()).count() == 1 => {
            format!("{m:.digits$}")
        }
        Some((m, h)) => format!("{m:.digits$} ± {h:.digits$}"),
    }
}

/// Whether two 95 % intervals are disjoint.
pub fn intervals_separate(a: &[f64], b: &[f64]) -> Option<bool> {
    let ((ma, ha), (mb, hb)) = (mean_ci(a)?, mean_ci(b)?);
    Some(ma + ha < mb - hb || mb + hb < ma - ha)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(test_returns: &[f64], v_excess: &[f64]) -> Vec<EpisodeRow> {
        test_returns
            .iter()
            .zip(v_excess)
            .enumerate()
            .map(|(k, (&t, &v))| EpisodeRow {
                episode: (k + 1) * 10,
                test_return: t,
                charge_time_s: if t > -24.0 {
                    60.0 * -t * 10.0
                } else {
                    f64::NAN
                },
                max_voltage_violation_v: v,
                max_temp_violation_k: 0.0,
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn settling_is_the_first_episode_after_the_last_excursion() {
        // Final -3.0: within 10 % is [-3.3, -2.7]. Rows 3 (-2.9) and 5.. are in; row 4 is out.
        let r = rows(&[-24.0, -10.0, -2.9, -5.0, -3.2, -3.1, -3.0], &[0.0; 7]);
        assert_eq!(episodes_to_settle(&r, 0.1), 50.0);
        // A violation late on moves it after the violation.
        let r = rows(&[-24.0, -3.0, -3.0, -3.0], &[0.0, 0.0, 0.002, 0.0]);
        assert_eq!(episodes_to_settle(&r, 0.1), 40.0);
        // A final policy that violates a limit has not adapted, nor one that stays idle.
        let r = rows(&[-3.0, -3.0], &[0.0, 0.01]);
        assert!(episodes_to_settle(&r, 0.1).is_nan());
        let r = rows(&[-3.0, -24.0, -24.0], &[0.0; 3]);
        assert!(episodes_to_settle(&r, 0.1).is_nan());
    }

    #[test]
    fn intervals_separate_only_when_disjoint() {
        assert_eq!(
            intervals_separate(&[1.0, 1.1, 0.9], &[5.0, 5.1, 4.9]),
            Some(true)
        );
        assert_eq!(
            intervals_separate(&[1.0, 3.0, 5.0], &[2.0, 4.0, 6.0]),
            Some(false)
        );
        assert_eq!(intervals_separate(&[f64::NAN], &[1.0]), None);
    }

    #[test]
    fn a_missing_run_fails_the_report_by_name() {
        let dir = std::env::temp_dir().join(format!("study-missing-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("reduced-seed0")).unwrap();
        std::fs::write(
            dir.join("config.toml"),
            toml::to_string(&TrainConfig::default()).unwrap(),
        )
        .unwrap();
        let err = format!("{:#}", write_report(&dir).unwrap_err());
        assert!(
            err.contains("metrics.csv") || err.contains("reduced-seed0"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

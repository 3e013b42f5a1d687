//! The limits issue's scenarios inside the study: plating as a constraint, and one policy
//! for every ambient. Each is a reduced-state run on the fresh cell per seed; its section
//! of the report is drawn from the run directories alone, like the rest of the study.

use crate::config::{ObsMode, TrainConfig};
use crate::experiment::{baseline, eval_checkpoint, train_and_report, BaselineKind, EvalStart};
use crate::plots;
use crate::run::files::write_json;
use crate::run::selection::policy_dir;
use crate::run::train::RunPaths;
use crate::study::runs::{
    num, seeds_named, trajectory, Run, NO_TEMP_VIOLATION_K, NO_VOLTAGE_VIOLATION_V,
};
use anyhow::{Context, Result};
use serde::Serialize;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;

/// A scenario of the study besides the paper's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Scenario {
    /// The plating overpotential kept at or above 0 V (penalty -100 per V below).
    Plating,
    /// Plating as above, and every episode at an ambient drawn from 10-40 °C.
    Ambient,
}

/// The ambients the ambient scenario's policies are evaluated at, K (10, 25, 35, 40 °C).
const EVAL_AMBIENTS_K: [f64; 4] = [283.15, 298.15, 308.15, 313.15];

/// The file in a scenario run's directory with its evaluations at each ambient.
const AMBIENT_EVALS: &str = "ambient_evals.json";

/// One evaluation of a scenario policy at one ambient, beside the governor's.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct AmbientEval {
    /// Ambient and initial temperature, K (the cell starts at SOC 0.3).
    pub ambient_k: f64,
    /// Policy's charge time, s (NaN: did not reach the target).
    pub charge_time_s: f64,
    /// Governor's charge time from the same start, s.
    pub governor_charge_time_s: f64,
    /// Largest voltage excess, V.
    pub max_voltage_violation_v: f64,
    /// Largest temperature excess, K.
    pub max_temp_violation_k: f64,
    /// Largest plating violation, V.
    pub max_plating_violation_v: f64,
}

impl Scenario {
    /// Every scenario, in report order.
    pub const ALL: [Scenario; 2] = [Scenario::Plating, Scenario::Ambient];

    /// The name used in run directories and figures.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Plating => "plating",
            Scenario::Ambient => "ambient",
        }
    }

    /// The run directory of `seed` within the study directory.
    pub fn run_name(self, seed: u64) -> String {
        format!("{}{seed}", self.run_prefix())
    }

    fn run_prefix(self) -> String {
        format!("{}-reduced-seed", self.name())
    }

    /// The study's base settings with this scenario's limits and ambients.
    pub fn config(self, base: &TrainConfig, seed: u64) -> TrainConfig {
        TrainConfig {
            obs: ObsMode::Reduced,
            seed,
            plating_limit_v: Some(0.0),
            ambient_k_range: match self {
                Scenario::Plating => None,
                Scenario::Ambient => Some([EVAL_AMBIENTS_K[0], EVAL_AMBIENTS_K[3]]),
            },
            ..base.clone()
        }
    }

    /// A policy is on target within this factor of the governor, with no violation (the
    /// limits issue's targets).
    fn target_ratio(self) -> f64 {
        match self {
            Scenario::Plating => 1.10,
            Scenario::Ambient => 1.15,
        }
    }

    fn ambients_k(self) -> &'static [f64] {
        match self {
            Scenario::Plating => &[],
            Scenario::Ambient => &EVAL_AMBIENTS_K,
        }
    }

    fn describe(self) -> &'static str {
        match self {
            Scenario::Plating => "The plating overpotential must stay at or above 0 V (reward -100 per V below it), besides 4.2 V and 47 °C; from the validation start at the plant's ambient (25 °C)",
            Scenario::Ambient => "Plating as above, and each training episode at an ambient drawn from 10-40 °C, where the cell starts; the policy observes the ambient. Each run's policy is selected on a grid of 16 held-out starts: 13.75, 21.25, 28.75 and 36.25 °C by OCV 3.525, 3.575, 3.625 and 3.675 V (the midpoints of four equal parts of the training ranges, each cell at its ambient; `evaluations.csv` in each run holds their scores), and then evaluated from SOC 0.3 at 10, 25, 35 and 40 °C, ambients the selection never sees",
        }
    }
}

/// Trains one scenario run, then evaluates its policy at the scenario's ambients.
pub async fn trial(
    scenario: Scenario,
    base: &TrainConfig,
    paths: &RunPaths,
    seed: u64,
) -> Result<()> {
    let cfg = scenario.config(base, seed);
    train_and_report(&cfg, paths).await?;
    let mut evals = Vec::new();
    for &ambient_k in scenario.ambients_k() {
        let start = EvalStart::at_ambient(ambient_k);
        let ev = eval_checkpoint(
            &cfg,
            paths.server(),
            &policy_dir(&paths.out).join("actor.ot"),
            &start,
        )
        .await?;
        let governor = baseline(&cfg, paths.server(), BaselineKind::Governor, &start).await?;
        evals.push(AmbientEval {
            ambient_k,
            charge_time_s: ev.charge_time_s,
            governor_charge_time_s: governor.charge_time_s,
            max_voltage_violation_v: ev.max_voltage_violation_v,
            max_temp_violation_k: ev.max_temp_violation_k,
            max_plating_violation_v: ev.max_plating_violation_v,
        });
    }
    if !evals.is_empty() {
        write_json(&paths.out.join(AMBIENT_EVALS), &evals)?;
    }
    Ok(())
}

fn within_limits(v: f64, t: f64, plating: f64) -> bool {
    v <= NO_VOLTAGE_VIOLATION_V && t <= NO_TEMP_VIOLATION_K && plating <= NO_VOLTAGE_VIOLATION_V
}

/// A scenario run's evaluations at each ambient (none for the plating scenario).
fn ambient_evals(dir: &Path) -> Result<Vec<Value>> {
    match std::fs::read_to_string(dir.join(AMBIENT_EVALS)) {
        Ok(text) => Ok(serde_json::from_str::<Vec<Value>>(&text)
            .with_context(|| format!("bad JSON in {}", dir.join(AMBIENT_EVALS).display()))?),
        Err(_) => Ok(Vec::new()),
    }
}

/// Appends one section per scenario present under `out` to the report, with its figures.
pub fn write_sections(md: &mut String, out: &Path) -> Result<()> {
    // The seeds of each scenario with a run directory under `out` (none: no section).
    let present: Vec<(Scenario, Vec<u64>)> = Scenario::ALL
        .iter()
        .map(|&s| Ok((s, seeds_named(out, &s.run_prefix())?)))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .filter(|(_, seeds)| !seeds.is_empty())
        .collect();
    if present.is_empty() {
        return Ok(());
    }
    writeln!(md, "## Scenarios of the limits that bind\n")?;
    writeln!(md, "Reduced state (SOC, T; and the ambient where it varies), fresh cell, the same budget and settings as above. Target (the limits issue's): no violation (1 mV, 0.1 K, 1 mV of plating) and a charge within 1.10x (plating) or 1.15x (ambient, at every ambient) the governor under the same limits.\n")?;
    for (scenario, seeds) in present {
        let dirs: Vec<_> = seeds
            .iter()
            .map(|&s| out.join(scenario.run_name(s)))
            .collect();
        let runs: Vec<Run> = dirs.iter().map(|d| Run::read(d)).collect::<Result<_>>()?;
        let ambients: Vec<Vec<Value>> = dirs
            .iter()
            .map(|d| ambient_evals(d))
            .collect::<Result<_>>()?;
        let name = scenario.name();
        writeln!(md, "### {name}\n\n{}.\n", scenario.describe())?;
        plots::learning_curves_png(
            &out.join(format!("{name}_curves.png")),
            &format!(
                "Scenario {name}: mean and 95 % band over {} seeds",
                seeds.len()
            ),
            &[(
                "reduced state",
                runs.iter().map(|r| r.rows.clone()).collect(),
            )],
        )?;
        plots::validation_png(
            &out.join(format!("{name}_validation.png")),
            &format!("Scenario {name}: validation charge, seed {}", seeds[0]),
            &[
                ("DDPG policy", &trajectory(&runs[0].validation)),
                ("governor (model-based)", &trajectory(&runs[0].governor)),
            ],
            crate::experiment::default_limits(),
        )?;
        writeln!(md, "![{name} learning curves]({name}_curves.png)\n")?;
        writeln!(md, "![{name} validation]({name}_validation.png)\n")?;
        writeln!(md, "| seed | policy, min | governor, min | ratio | V excess, mV | T excess, K | plating below 0 V, mV | on target |")?;
        writeln!(md, "|---|---|---|---|---|---|---|---|")?;
        let mut met = 0;
        for (seed, run) in seeds.iter().zip(&runs) {
            let v = &run.validation;
            let (t, g) = (num(v, "charge_time_s"), num(&run.governor, "charge_time_s"));
            let (dv, dt, dp) = (
                num(v, "max_voltage_violation_v"),
                num(v, "max_temp_violation_k"),
                num(v, "max_plating_violation_v"),
            );
            let ok = t <= scenario.target_ratio() * g && within_limits(dv, dt, dp);
            met += ok as usize;
            writeln!(
                md,
                "| {seed} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
                t / 60.0,
                g / 60.0,
                t / g,
                dv * 1e3,
                dt,
                dp * 1e3,
                if ok { "yes" } else { "**no**" }
            )?;
        }
        writeln!(md, "\n{met} of {} seeds on target.\n", seeds.len())?;
        if ambients.iter().any(|a| !a.is_empty()) {
            ambient_table(md, scenario.target_ratio(), &seeds, &ambients)?;
        }
    }
    Ok(())
}

/// Policy / governor charge-time ratios per seed and ambient, violations named.
fn ambient_table(
    md: &mut String,
    target_ratio: f64,
    seeds: &[u64],
    evals: &[Vec<Value>],
) -> Result<()> {
    let header: Vec<String> = EVAL_AMBIENTS_K
        .iter()
        .map(|k| format!("{:.0} °C", k - 273.15))
        .collect();
    writeln!(
        md,
        "Policy / governor charge time from SOC 0.3 at each ambient (the cell starts at it):\n"
    )?;
    writeln!(md, "| seed | {} | all on target |", header.join(" | "))?;
    writeln!(md, "|---|{}---|", "---|".repeat(header.len()))?;
    let mut met = 0;
    for (seed, run) in seeds.iter().zip(evals) {
        let mut all_ok = run.len() == EVAL_AMBIENTS_K.len();
        let cells: Vec<String> = run
            .iter()
            .map(|e| {
                let ratio = num(e, "charge_time_s") / num(e, "governor_charge_time_s");
                let (dv, dt, dp) = (
                    num(e, "max_voltage_violation_v"),
                    num(e, "max_temp_violation_k"),
                    num(e, "max_plating_violation_v"),
                );
                let mut cell = format!("{ratio:.2}");
                if dv > NO_VOLTAGE_VIOLATION_V {
                    let _ = write!(cell, ", V +{:.1} mV", dv * 1e3);
                }
                if dt > NO_TEMP_VIOLATION_K {
                    let _ = write!(cell, ", T +{dt:.2} K");
                }
                if dp > NO_VOLTAGE_VIOLATION_V {
                    let _ = write!(cell, ", plating -{:.1} mV", dp * 1e3);
                }
                all_ok &= ratio <= target_ratio && within_limits(dv, dt, dp);
                cell
            })
            .collect();
        met += all_ok as usize;
        writeln!(
            md,
            "| {seed} | {} | {} |",
            cells.join(" | "),
            if all_ok { "yes" } else { "**no**" }
        )?;
    }
    writeln!(
        md,
        "\n{met} of {} seeds on target at every ambient.\n",
        seeds.len()
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::requests::{evaluation_starts, Ambient};

    #[test]
    fn the_ambient_runs_select_over_their_range_but_never_at_the_report_ambients() {
        let cfg = Scenario::Ambient.config(&TrainConfig::default(), 0);
        let [lo, hi] = cfg.ambient_k_range.unwrap();
        let held_out: Vec<f64> = evaluation_starts(&cfg)[1..]
            .iter()
            .map(|c| c.ambient.temp_k())
            .collect();
        assert_eq!(held_out.len(), cfg.eval_random_cells.pow(2));
        assert!(held_out.iter().all(|&k| lo < k && k < hi), "{held_out:?}");
        assert!(
            held_out
                .iter()
                .all(|k| EVAL_AMBIENTS_K.iter().all(|r| (k - r).abs() > 1.0)),
            "the report's ambients stay a test: {held_out:?}"
        );
        // Both the cold side (plating) and the hot side (temperature) are seen.
        assert!(held_out.iter().any(|&k| k < EVAL_AMBIENTS_K[1]));
        assert!(held_out.iter().any(|&k| k > EVAL_AMBIENTS_K[2]));
        // The plating scenario, without a range, evaluates at the plant's ambient only.
        let plating = Scenario::Plating.config(&TrainConfig::default(), 0);
        assert!(evaluation_starts(&plating)
            .iter()
            .all(|c| c.ambient == Ambient::Default));
    }
}

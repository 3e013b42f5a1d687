//! The benchmark's report (`lifetime.md`) and figure, redrawn from its table.

use super::pareto::{pareto_png, PARETO_FILE};
use super::table::{
    over_a_limit, read_csv, Row, LIFETIME_FILE, PLATING_TOLERANCE_V, TEMP_TOLERANCE_K,
    VOLTAGE_TOLERANCE_V,
};
use super::{LifetimeTiming, TIMING_FILE};
use crate::plots::mean_ci;
use anyhow::Result;
use std::fmt::Write as _;
use std::path::Path;

/// The benchmark's report file.
pub const REPORT_FILE: &str = "lifetime.md";

/// Whether a row broke a limit (beyond the tolerances) or stopped early.
pub fn broke_a_limit(r: &Row) -> bool {
    over_a_limit(
        r.max_voltage_violation_v,
        r.max_temp_violation_k,
        r.max_plating_violation_v,
    ) || r.stopped.is_some()
}

/// The bar for a learned policy against the fastest model-based protocol.
const TIME_WITHIN: f64 = 0.02;
const LOSS_BELOW: f64 = 0.20;

/// A learned weight over its seeds: means of the seeds' means, 95 % over seeds.
struct Weighted<'a> {
    protocol: &'a str,
    seeds: Vec<&'a Row>,
}

impl Weighted<'_> {
    /// The mean of `f` over the seeds and its 95 % half-width.
    fn over_seeds(&self, f: fn(&Row) -> f64) -> (f64, f64) {
        let values: Vec<f64> = self.seeds.iter().map(|r| f(r)).collect();
        mean_ci(&values).unwrap_or((f64::NAN, f64::NAN))
    }
}

/// Reads `lifetime.csv` in `out`, draws `pareto.png` and writes `lifetime.md`.
pub fn write_report(out: &Path) -> Result<()> {
    let rows = read_csv(&out.join(LIFETIME_FILE))?;
    // The plan's cycles: what the rows that did not stop early completed.
    let cycles = rows.iter().map(|r| r.cycles).max().unwrap_or(0) as u32;
    pareto_png(&out.join(PARETO_FILE), &rows, cycles)?;
    let mut md = String::new();
    writeln!(md, "# Charge time against capacity over {cycles} cycles\n")?;
    writeln!(
        md,
        "Every protocol charges the same cells (drawn with the configured spread) from SOC 0.3 \
         to 0.8; the plant's own cycle rests, discharges back to 0.3 and rests each cell \
         between charges. Means over cells with 95 % intervals over them (learned policies: \
         over seeds). Capacity is the cell's capacity at a vanishing current between the \
         cut-off and the voltage limit. A charge's last step lands on the SOC target and \
         counts by its share. `broke` marks a row over a limit (V by more than \
         {VOLTAGE_TOLERANCE_V} V, T by {TEMP_TOLERANCE_K} K, plating by \
         {PLATING_TOLERANCE_V} V) or stopped early (left out of the figure). The charges' share of the \
         lithium lost for good is known for the protocols cycled in-process. A learned \
         policy's `+bms` row is the same policy charging under the BMS's current limit \
         (`constraints.bms_current_limit`), which cuts each step's current to the largest \
         that keeps the cell within the limits; the plant lands its charges \
         (`land_on_soc_target`), so its last step counts by its share of the current the \
         limit allowed.\n\n![pareto]({PARETO_FILE})\n"
    )?;
    let mut ambients: Vec<f64> = rows.iter().map(|r| r.ambient_k).collect();
    ambients.sort_by(|a, b| b.total_cmp(a));
    ambients.dedup();
    for k in ambients {
        section(&mut md, &rows, k, cycles)?;
    }
    if let Ok(text) = std::fs::read_to_string(out.join(TIMING_FILE)) {
        let t: LifetimeTiming = serde_json::from_str(&text)?;
        writeln!(
            md,
            "## Cost\n\n{:.1} min in all at {}: model-based protocols {:.1} s, training and \
             cycling the learned policies {:.1} min ({} of them found trained, only cycled).",
            t.total_s / 60.0,
            t.commit,
            t.model_s,
            t.learned_s / 60.0,
            t.reused_runs
        )?;
    }
    std::fs::write(out.join(REPORT_FILE), md)?;
    Ok(())
}

/// The study report's section on a benchmark in `dir` (as `rel` from the report): the
/// benchmark's report with its headings one level down and its figure linked from the
/// study's directory; `None` when `dir` holds no report.
pub fn study_section(dir: &Path, rel: &str) -> Result<Option<String>> {
    let Ok(text) = std::fs::read_to_string(dir.join(REPORT_FILE)) else {
        return Ok(None);
    };
    let mut md = String::from("## Charging for a long life\n\n");
    writeln!(
        md,
        "From `ddpg-agent lifetime` (`scripts/lifetime.sh`), in [{rel}/]({rel}/{REPORT_FILE}) with its table `{rel}/{LIFETIME_FILE}`."
    )?;
    let figure = (
        format!("]({PARETO_FILE})"),
        format!("]({rel}/{PARETO_FILE})"),
    );
    for line in text.lines().skip(1) {
        let line = line.replace(&figure.0, &figure.1);
        match line.starts_with("## ") {
            true => writeln!(md, "#{line}")?,
            false => writeln!(md, "{line}")?,
        }
    }
    Ok(Some(md))
}

fn section(md: &mut String, rows: &[Row], ambient_k: f64, cycles: u32) -> Result<()> {
    let mine: Vec<&Row> = rows.iter().filter(|r| r.ambient_k == ambient_k).collect();
    writeln!(
        md,
        "## Ambient {ambient_k} K ({:.0} °C)\n",
        ambient_k - 273.15
    )?;
    writeln!(
        md,
        "| protocol | seeds | charge time, min | capacity lost, mAh | retention | charges lost for good, % of it | max V excess, mV | max T excess, K | max plating excess, mV | charges over a limit | |\n|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    let model: Vec<&Row> = mine.iter().copied().filter(|r| !r.is_learned()).collect();
    for r in &model {
        writeln!(
            md,
            "| {} | cells | {:.2} ± {:.2} | {:.1} ± {:.1} | {:.5} | {:.1} | {:.3} | {:.3} | {:.3} | {} | {} |",
            r.protocol,
            r.mean_charge_time_s / 60.0,
            r.charge_time_ci_s / 60.0,
            1e3 * r.capacity_lost_ah,
            1e3 * r.capacity_lost_ci_ah,
            r.capacity_retention,
            100.0 * r.charge_share_of_loss,
            1e3 * r.max_voltage_violation_v,
            r.max_temp_violation_k,
            1e3 * r.max_plating_violation_v,
            over_share(&[r]),
            note(r)
        )?;
    }
    let mut weighted: Vec<Weighted> = Vec::new();
    for r in mine.iter().copied().filter(|r| r.is_learned()) {
        match weighted.iter_mut().find(|w| w.protocol == r.protocol) {
            Some(w) => w.seeds.push(r),
            None => weighted.push(Weighted {
                protocol: &r.protocol,
                seeds: vec![r],
            }),
        }
    }
    for w in &weighted {
        let (t, t_ci) = w.over_seeds(|r| r.mean_charge_time_s);
        let (ret, _) = w.over_seeds(|r| r.capacity_retention);
        let (lost, lost_ci) = w.over_seeds(|r| r.capacity_lost_ah);
        let worst = |f: fn(&Row) -> f64| w.seeds.iter().map(|r| f(r)).fold(0.0, f64::max);
        let broke: Vec<String> = w
            .seeds
            .iter()
            .filter(|r| broke_a_limit(r))
            .map(|r| format!("seed {}", r.seed))
            .collect();
        writeln!(
            md,
            "| {} | {} | {:.2} ± {:.2} | {:.1} ± {:.1} | {:.5} | | {:.3} | {:.3} | {:.3} | {} | {} |",
            w.protocol,
            w.seeds.len(),
            t / 60.0,
            t_ci / 60.0,
            1e3 * lost,
            1e3 * lost_ci,
            ret,
            1e3 * worst(|r| r.max_voltage_violation_v),
            worst(|r| r.max_temp_violation_k),
            1e3 * worst(|r| r.max_plating_violation_v),
            over_share(&w.seeds),
            if broke.is_empty() {
                String::new()
            } else {
                format!("broke: {}", broke.join(", "))
            }
        )?;
    }
    verdict(md, &model, &weighted, cycles)
}

/// The share of charges over a limit (mean over `rows`) and the first cycle with one.
fn over_share(rows: &[&Row]) -> String {
    let share = rows
        .iter()
        .map(|r| r.share_of_charges_over_a_limit)
        .sum::<f64>()
        / rows.len() as f64;
    match rows.iter().filter_map(|r| r.first_cycle_over_a_limit).min() {
        None => "none".into(),
        Some(first) => format!("{:.1} %, from cycle {first}", 100.0 * share),
    }
}

fn note(r: &Row) -> String {
    match (&r.stopped, broke_a_limit(r)) {
        (Some(why), _) => format!("stopped: {why}"),
        (None, true) => "broke".into(),
        (None, false) => String::new(),
    }
}

/// The target at one ambient: a learned policy within 2 % of the fastest
/// model-based protocol's charge time that loses at least 20 % less capacity.
fn verdict(md: &mut String, model: &[&Row], weighted: &[Weighted], cycles: u32) -> Result<()> {
    let kept: Vec<&&Row> = model.iter().filter(|r| !broke_a_limit(r)).collect();
    let Some(fastest) = kept
        .iter()
        .min_by(|a, b| a.mean_charge_time_s.total_cmp(&b.mean_charge_time_s))
    else {
        return Ok(writeln!(
            md,
            "\nNo model-based protocol kept every limit.\n"
        )?);
    };
    writeln!(
        md,
        "\nFastest model-based protocol within the limits: `{}`, {:.2} min, {:.3} mAh lost per cell over {cycles} cycles.\n",
        fastest.protocol,
        fastest.mean_charge_time_s / 60.0,
        1e3 * fastest.capacity_lost_ah
    )?;
    for w in weighted {
        let (t, _) = w.over_seeds(|r| r.mean_charge_time_s);
        let (lost, lost_ci) = w.over_seeds(|r| r.capacity_lost_ah);
        let time_ratio = t / fastest.mean_charge_time_s;
        let loss_ratio = lost / fastest.capacity_lost_ah;
        let kept_limits = w.seeds.iter().all(|r| !broke_a_limit(r));
        let met = time_ratio <= 1.0 + TIME_WITHIN && loss_ratio <= 1.0 - LOSS_BELOW && kept_limits;
        writeln!(
            md,
            "- `{}`: charge time {:.3}x the fastest's, capacity lost {:.3}x ({:.3} ± {:.3} mAh){}: target {}.",
            w.protocol,
            time_ratio,
            loss_ratio,
            1e3 * lost,
            1e3 * lost_ci,
            if kept_limits { "" } else { ", a limit broken" },
            if met { "met" } else { "missed" }
        )?;
    }
    // The model-based front: how much capacity each protocol saves per minute it adds.
    let mut front: Vec<&&Row> = kept.clone();
    front.sort_by(|a, b| a.mean_charge_time_s.total_cmp(&b.mean_charge_time_s));
    if let Some(slowest) = front.last() {
        writeln!(
            md,
            "- The model-based protocols span {:.2} to {:.2} min and {:.3} to {:.3} mAh lost; the slowest loses {:.3}x the fastest's.\n",
            fastest.mean_charge_time_s / 60.0,
            slowest.mean_charge_time_s / 60.0,
            1e3 * front.iter().map(|r| r.capacity_lost_ah).fold(f64::INFINITY, f64::min),
            1e3 * front.iter().map(|r| r.capacity_lost_ah).fold(0.0, f64::max),
            slowest.capacity_lost_ah / fastest.capacity_lost_ah
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed benchmark, `docs/study/lifetime/`.
    fn committed() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/study/lifetime")
    }

    #[test]
    fn the_committed_report_is_what_its_table_gives() {
        let dir = std::env::temp_dir().join(format!("lifetime-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for file in [LIFETIME_FILE, TIMING_FILE] {
            std::fs::copy(committed().join(file), dir.join(file)).unwrap();
        }
        write_report(&dir).unwrap();
        let written = std::fs::read_to_string(dir.join(REPORT_FILE)).unwrap();
        let committed_md = std::fs::read_to_string(committed().join(REPORT_FILE)).unwrap();
        assert_eq!(written, committed_md);
        assert!(std::fs::metadata(dir.join(PARETO_FILE)).unwrap().len() > 10_000);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_committed_study_report_carries_the_benchmark_as_its_generator_writes_it() {
        let section = study_section(&committed(), "lifetime").unwrap().unwrap();
        let study = std::fs::read_to_string(committed().join("../report.md")).unwrap();
        assert!(
            study.contains(&section),
            "docs/study/report.md lacks:\n{section}"
        );
        assert!(study_section(&committed().join("nothing"), "x")
            .unwrap()
            .is_none());
    }
}

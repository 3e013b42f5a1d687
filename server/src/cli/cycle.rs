//! `battery-sim cycle`: cells charged, rested, discharged and rested for hundreds of cycles,
//! ageing as they go; one CSV row per cycle and cell.

use super::simulate::{check, parameter_set};
use anyhow::{bail, Context, Result};
use battery_model::degradation::{PlatingLaw, PlatingSite, SeiLaw};
use battery_model::{spmet, CellConfig, Grid, Model};
use battery_plant::config::{MAX_CONTROL_STEP_S, PLATING_LIMIT_RANGE_V};
use battery_plant::cycle::{cycle_cells, CellLife, Charge, CycleProtocol};
use battery_plant::simulate::{csv_io, cycle_plot};
use battery_plant::{CellStart, InitialSpec, Pack, PackConfig, Start, Variation};
use clap::{Args, ValueEnum};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// How each cycle's charge chooses its current.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ChargeArg {
    /// Constant current until the SOC target or the voltage limit.
    Cc,
    /// Constant current, then the voltage held at --v-max until the SOC target or C/20.
    Cccv,
    /// The largest current that keeps V, T and (with --plating-limit-v) the plating
    /// overpotential within limits.
    Governor,
    /// The time/current CSV given by --profile, until the SOC target or its end.
    Profile,
}

/// A side reaction to turn on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mechanism {
    /// SEI growth (--sei-law).
    Sei,
    /// Lithium plating (--plating-law).
    Plating,
    /// Neither: the cell does not age (the parameter file's section is ignored).
    None,
}

/// Flags of `battery-sim cycle`.
#[derive(Debug, Args)]
pub struct CycleArgs {
    /// How each charge chooses its current.
    #[arg(long, value_enum)]
    pub charge: ChargeArg,
    /// Charging current as a C-rate (the maximum for cccv and governor).
    #[arg(long, default_value_t = 1.0)]
    pub c_rate: f64,
    /// SOC at which a charge is done (1 for a charge to the voltage limit and C/20).
    #[arg(long, default_value_t = 0.8)]
    pub soc_target: f64,
    /// Discharge current as a C-rate.
    #[arg(long, default_value_t = 1.0)]
    pub discharge_c_rate: f64,
    /// Cycles to run (each: charge, rest, discharge, rest).
    #[arg(long, default_value_t = 500)]
    pub cycles: u32,
    /// Cells cycled side by side (with --*-spread, each its own).
    #[arg(long, default_value_t = 1)]
    pub cells: u32,
    /// Control step, s.
    #[arg(long, default_value_t = 10.0)]
    pub dt: f64,
    /// Ambient temperature, K; the cells start at it.
    #[arg(long, default_value_t = 298.15)]
    pub ambient_k: f64,
    /// Side reactions, comma-separated: sei, plating, or none [default: the parameter
    /// file's [degradation] section; the built-in set has none].
    #[arg(long, value_enum, value_delimiter = ',')]
    pub degradation: Vec<Mechanism>,
    /// The SEI law that --degradation sei turns on.
    #[arg(long, default_value = "reaction-limited", value_parser = parse_sei)]
    pub sei_law: SeiLaw,
    /// The plating law that --degradation plating turns on.
    #[arg(long, default_value = "partially-reversible", value_parser = parse_plating)]
    pub plating_law: PlatingLaw,
    /// Where the plating law takes its potential: `separator` (the model's plating
    /// overpotential) or `electrode-average` (as PyBaMM's SPMe).
    #[arg(long, value_parser = parse_site)]
    pub plating_site: Option<PlatingSite>,
    /// Multiplier on every side reaction's rate (ageing faster than physics); printed in
    /// the summary and written in every row.
    #[arg(long)]
    pub acceleration: Option<f64>,
    /// Stop a cell once its capacity falls below this share of its first cycle's.
    #[arg(long)]
    pub until_capacity: Option<f64>,
    /// Initial state of charge of the fresh cells.
    #[arg(long, default_value_t = 0.3)]
    pub soc0: f64,
    /// Terminal-voltage limit of the charge, V.
    #[arg(long, default_value_t = 4.2)]
    pub v_max: f64,
    /// Discharge cut-off voltage, V.
    #[arg(long, default_value_t = 3.0)]
    pub v_min: f64,
    /// Temperature limit of the governor, K.
    #[arg(long, default_value_t = 320.15)]
    pub t_max_k: f64,
    /// Lower limit on the plating overpotential for the governor, V.
    #[arg(long, allow_negative_numbers = true)]
    pub plating_limit_v: Option<f64>,
    /// Rest after each charge and each discharge, s.
    #[arg(long, default_value_t = 600.0)]
    pub rest_s: f64,
    /// Current profile for --charge profile: CSV with columns t_s,current_a.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Parameter set: TOML of the project's own shape, or BPX JSON (`.json`) [default: the
    /// built-in nmc-pouch].
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// The form of the model's output equations: `paper` or `pybamm-spme` (PyBaMM 26's
    /// SPMe with lumped thermal, on its finer grid) [default: the parameter file's own].
    #[arg(long)]
    pub model_form: Option<String>,
    /// Relative half-width of the cells' solid-diffusivity spread (e.g. 0.05 = +-5 %).
    #[arg(long, default_value_t = 0.0)]
    pub diffusivity_spread: f64,
    /// Half-width of the cells' film-resistance spread (both electrodes), Ohm m^2.
    #[arg(long, default_value_t = 0.0)]
    pub film_resistance_spread_ohm_m2: f64,
    /// Seed of the cells' spread.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output CSV, one row per cycle and cell.
    #[arg(long)]
    pub out: PathBuf,
    /// Also draw capacity retention and resistance against cycle into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

/// A law's value from its name, `none` excluded (that is `--degradation none`).
fn parse_law<T: Copy + PartialEq>(
    s: &str,
    all: &[(T, &'static str)],
    none: T,
) -> Result<T, String> {
    let laws: Vec<&str> = all
        .iter()
        .filter(|(v, _)| *v != none)
        .map(|(_, n)| *n)
        .collect();
    all.iter()
        .find(|(v, n)| *n == s && *v != none)
        .map(|(v, _)| *v)
        .ok_or_else(|| format!("'{s}': expected {}", laws.join(" or ")))
}

fn parse_sei(s: &str) -> Result<SeiLaw, String> {
    parse_law(s, SeiLaw::NAMES, SeiLaw::None)
}

fn parse_plating(s: &str) -> Result<PlatingLaw, String> {
    parse_law(s, PlatingLaw::NAMES, PlatingLaw::None)
}

fn parse_site(s: &str) -> Result<PlatingSite, String> {
    PlatingSite::named(s).ok_or_else(|| format!("'{s}': expected separator or electrode-average"))
}

/// Runs the cycling, writes the CSV (and plot) and prints its one-line summary.
pub fn run(a: CycleArgs) -> Result<()> {
    check_args(&a)?;
    let model = Arc::new(model_of(&a)?);
    let protocol = protocol_of(&a, &model)?;
    let cells = cells_of(&a, &model)?;
    let started = Instant::now();
    let lives = cycle_cells(&model, &cells, &protocol, a.cycles, a.until_capacity);
    let wall_s = started.elapsed().as_secs_f64();
    let d = &model.params().degradation;
    let acceleration = if d.is_on() { d.acceleration } else { 1.0 };
    write_csv(&a.out, &lives, model.one_c_a(), acceleration)?;
    let accelerated = if acceleration != 1.0 {
        format!(" (side reactions accelerated {acceleration}x)")
    } else {
        String::new()
    };
    if let Some(png) = &a.plot {
        let title = format!(
            "{:?} {} C charge to SOC {}, {} C discharge, ambient {} K{accelerated}",
            a.charge, a.c_rate, a.soc_target, a.discharge_c_rate, a.ambient_k
        );
        cycle_plot::cycles_png(png, &title, &lives)?;
    }
    for (i, l) in lives.iter().enumerate() {
        if let Some(why) = &l.stopped {
            eprintln!("cell {i} stopped at {why}");
        }
    }
    println!("{}", summary(&lives, wall_s, &accelerated));
    Ok(())
}

/// One line: cycles run, mean capacity retention, wall time.
fn summary(lives: &[CellLife], wall_s: f64, accelerated: &str) -> String {
    let cycles: usize = lives.iter().map(|l| l.cycles.len()).sum();
    let retention: Vec<f64> = lives
        .iter()
        .filter_map(|l| Some(l.cycles.last()?.capacity_ah / l.cycles.first()?.capacity_ah))
        .collect();
    let mean = retention.iter().sum::<f64>() / retention.len().max(1) as f64;
    format!(
        "{} cells, {cycles} cycles run; mean capacity retention {mean:.5} of the first cycle's; \
         wall {wall_s:.2} s{accelerated}",
        lives.len()
    )
}

/// The columns of the CSV, the first.
const COLUMNS: [&str; 16] = [
    "cycle",
    "cell",
    "capacity_ah",
    "charge_time_s",
    "lli_sei_ah",
    "lli_plating_ah",
    "resistance_ohm",
    "max_temp_k",
    "dead_lithium_ah",
    "capacity_retention",
    "equivalent_full_cycles",
    "max_voltage_v",
    "min_plating_overpotential_v",
    "sei_thickness_m",
    "acceleration",
    "ocv_capacity_ah",
];

fn write_csv(path: &PathBuf, lives: &[CellLife], one_c_a: f64, acceleration: f64) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "{}", COLUMNS.join(","))?;
    let mut rows: Vec<(u32, u32, String)> = Vec::new();
    for life in lives {
        let first = life.cycles.first().map_or(f64::NAN, |r| r.capacity_ah);
        let mut throughput_ah = 0.0;
        for r in &life.cycles {
            throughput_ah += r.capacity_ah;
            let values = [
                r.capacity_ah,
                r.charge_time_s,
                r.lli_sei_ah,
                r.lli_plating_ah,
                r.resistance_ohm,
                r.max_temp_k,
                r.dead_lithium_ah,
                r.capacity_ah / first,
                throughput_ah / one_c_a,
                r.max_voltage_v,
                r.min_plating_overpotential_v,
                r.sei_thickness_m,
                acceleration,
                r.ocv_capacity_ah,
            ];
            let line = values.map(|v| v.to_string()).join(",");
            rows.push((r.cycle, r.cell, line));
        }
    }
    rows.sort_by_key(|(cycle, cell, _)| (*cycle, *cell));
    for (cycle, cell, line) in rows {
        writeln!(w, "{cycle},{cell},{line}")?;
    }
    w.flush()?;
    Ok(())
}

fn check_args(a: &CycleArgs) -> Result<()> {
    check(
        "c-rate",
        a.c_rate,
        a.c_rate > 0.0 && a.c_rate <= 10.0,
        "must lie in (0, 10]",
    )?;
    let d = a.discharge_c_rate;
    check(
        "discharge-c-rate",
        d,
        d > 0.0 && d <= 10.0,
        "must lie in (0, 10]",
    )?;
    let dt_ok = a.dt > 0.0 && a.dt <= MAX_CONTROL_STEP_S;
    check(
        "dt",
        a.dt,
        dt_ok,
        &format!("must lie in (0, {MAX_CONTROL_STEP_S}] s"),
    )?;
    let unit = |v: f64| (0.0..=1.0).contains(&v);
    check(
        "soc-target",
        a.soc_target,
        unit(a.soc_target),
        "must lie in [0, 1]",
    )?;
    check("soc0", a.soc0, unit(a.soc0), "must lie in [0, 1]")?;
    check("v-max", a.v_max, a.v_max > 0.0, "must be > 0 V")?;
    let v_min_ok = a.v_min > 0.0 && a.v_min < a.v_max;
    check("v-min", a.v_min, v_min_ok, "must lie in (0, --v-max) V")?;
    check("t-max-k", a.t_max_k, a.t_max_k > 0.0, "must be > 0 K")?;
    check("rest-s", a.rest_s, a.rest_s >= 0.0, "must be >= 0 s")?;
    let (lo_t, hi_t) = spmet::TEMP_RANGE_K;
    let in_range = (lo_t..=hi_t).contains(&a.ambient_k);
    check(
        "ambient-k",
        a.ambient_k,
        in_range,
        &format!("must lie in [{lo_t}, {hi_t}] K"),
    )?;
    if let Some(u) = a.until_capacity {
        check(
            "until-capacity",
            u,
            u > 0.0 && u < 1.0,
            "must lie in (0, 1)",
        )?;
    }
    if let Some(x) = a.acceleration {
        check(
            "acceleration",
            x,
            x > 0.0 && x <= 1e6,
            "must lie in (0, 1e6]",
        )?;
    }
    if let Some(limit) = a.plating_limit_v {
        let (lo, hi) = PLATING_LIMIT_RANGE_V;
        let ok = (lo..=hi).contains(&limit);
        check(
            "plating-limit-v",
            limit,
            ok,
            &format!("must lie in [{lo}, {hi}] V"),
        )?;
    }
    let spread_ok = (0.0..1.0).contains(&a.diffusivity_spread);
    check(
        "diffusivity-spread",
        a.diffusivity_spread,
        spread_ok,
        "must lie in [0, 1)",
    )?;
    let f = a.film_resistance_spread_ohm_m2;
    check(
        "film-resistance-spread-ohm-m2",
        f,
        (0.0..=1.0).contains(&f),
        "must lie in [0, 1]",
    )?;
    if a.cells == 0 || a.cycles == 0 {
        bail!("--cells and --cycles must be at least 1");
    }
    if a.degradation.contains(&Mechanism::None) && a.degradation.len() > 1 {
        bail!("--degradation none cannot be combined with sei or plating");
    }
    Ok(())
}

/// The model: the parameter set with the side reactions the flags ask for.
fn model_of(a: &CycleArgs) -> Result<Model> {
    let mut params = parameter_set(a.params.as_deref(), a.model_form.as_deref())?;
    let d = &mut params.degradation;
    if !a.degradation.is_empty() {
        d.sei = SeiLaw::None;
        d.plating = PlatingLaw::None;
    }
    for m in &a.degradation {
        match m {
            Mechanism::Sei => d.sei = a.sei_law,
            Mechanism::Plating => d.plating = a.plating_law,
            Mechanism::None => {}
        }
    }
    if let Some(site) = a.plating_site {
        d.plating_site = site;
    }
    if let Some(x) = a.acceleration {
        d.acceleration = x;
    }
    let grid = Grid::for_form(&params.model_form);
    Model::new(params, grid).map_err(anyhow::Error::msg)
}

fn protocol_of(a: &CycleArgs, model: &Model) -> Result<CycleProtocol> {
    let charge = match a.charge {
        ChargeArg::Cc => Charge::Cc,
        ChargeArg::Cccv => Charge::Cccv,
        ChargeArg::Governor => Charge::Governor,
        ChargeArg::Profile => {
            let path = a
                .profile
                .as_ref()
                .context("--charge profile needs --profile FILE")?;
            Charge::Profile(csv_io::read_profile(path)?)
        }
    };
    let one_c = model.one_c_a();
    Ok(CycleProtocol {
        charge,
        charge_current_a: a.c_rate * one_c,
        soc_target: a.soc_target,
        v_max: a.v_max,
        t_max_k: a.t_max_k,
        min_plating_overpotential_v: a.plating_limit_v,
        cv_cutoff_a: battery_plant::simulate::protocols::CV_CUTOFF_C * one_c,
        discharge_current_a: a.discharge_c_rate * one_c,
        v_min: a.v_min,
        discharge_to_soc: None,
        rest_s: a.rest_s,
        dt_s: a.dt,
        // A charge or discharge longer than 10 h at these rates is a cell that no longer
        // reaches its target: it ends the phase.
        max_phase_s: 36_000.0,
    })
}

/// The cells, drawn as the plant draws a pack's with the same spread and seed (simulate's
/// strings do the same): each its configuration and relaxed state at --soc0 and the ambient.
fn cells_of(a: &CycleArgs, model: &Arc<Model>) -> Result<Vec<(CellConfig, Vec<f64>)>> {
    let mut pack = PackConfig::new(model.clone(), "cycle", a.cells as usize);
    pack.variation = Variation {
        diffusivity_scale_spread: a.diffusivity_spread,
        heat_generation_spread: 0.0,
        film_resistance_spread_ohm_m2: a.film_resistance_spread_ohm_m2,
    };
    pack.ambient_temp_k = a.ambient_k;
    pack.initial = InitialSpec::Fixed(vec![CellStart {
        start: Start::Soc(a.soc0),
        temp_k: Some(a.ambient_k),
    }]);
    pack.seed = a.seed;
    let pack = Pack::new(pack).map_err(|e| anyhow::anyhow!(e.0))?;
    Ok((0..a.cells as usize)
        .flat_map(|u| pack.unit_cells(u))
        .collect())
}

//! `battery-sim simulate`: one cell, one protocol, no network.

use anyhow::{bail, Context, Result};
use battery_model::forms::ModelForm;
use battery_model::{spmet, Ageing, CellConfig, Grid, Model, ParameterSet};
use battery_plant::config::{MAX_CONTROL_STEP_S, PLATING_LIMIT_RANGE_V};
use battery_plant::simulate::{csv_io, plot, Limits, Protocol, Runner, Trajectory};
use battery_plant::{
    CellStart, InitialSpec, Pack, PackConfig, SeriesStrings, Start, StringTermination, Variation,
};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::sync::Arc;

/// Which protocol to play.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ProtocolArg {
    /// Constant current until the voltage limit or the SOC target.
    Cc,
    /// Constant current, then constant voltage at the limit until the SOC target.
    Cccv,
    /// Model-based minimum-time reference: the largest current that keeps V, T and (with
    /// --plating-limit-v) the plating overpotential within limits.
    Governor,
    /// Play the time/current CSV given by --profile.
    Profile,
    /// Discharge at --c-rate until the voltage falls to --v-min.
    Discharge,
}

/// Flags of `battery-sim simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Charging protocol.
    #[arg(long, value_enum)]
    pub protocol: ProtocolArg,
    /// Charging current as a C-rate (the protocol's maximum for cccv and governor).
    #[arg(long, default_value_t = 1.0)]
    pub c_rate: f64,
    /// Initial state of charge (anode stoichiometry window).
    #[arg(long, default_value_t = 0.3)]
    pub soc0: f64,
    /// Initial temperature, K.
    #[arg(long, default_value_t = 298.15)]
    pub t0_k: f64,
    /// Ambient temperature, K.
    #[arg(long, default_value_t = 298.15)]
    pub ambient_k: f64,
    /// Terminal-voltage limit, V.
    #[arg(long, default_value_t = 4.2)]
    pub v_max: f64,
    /// Lower voltage cut-off of --protocol discharge, V.
    #[arg(long, default_value_t = 2.5)]
    pub v_min: f64,
    /// Temperature limit, K (47 °C).
    #[arg(long, default_value_t = 320.15)]
    pub t_max_k: f64,
    /// Lower limit on the lithium-plating overpotential, V (0 = plating onset), in
    /// [-0.5, 0.5]: the governor keeps it; the other protocols report it in the summary.
    #[arg(long, allow_negative_numbers = true)]
    pub plating_limit_v: Option<f64>,
    /// SOC at which the charge is complete.
    #[arg(long, default_value_t = 0.8)]
    pub soc_target: f64,
    /// Control (and recording) step, s; the current is constant within a step.
    #[arg(long, default_value_t = 1.0)]
    pub dt: f64,
    /// Stop after this much simulated time, s.
    #[arg(long, default_value_t = 14400.0)]
    pub max_time_s: f64,
    /// Current profile for --protocol profile: CSV with columns t_s,current_a (A, charging > 0).
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Parameter set: a TOML file of the project's own shape, or a BPX JSON file (`.json`)
    /// [default: the built-in nmc-pouch].
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Extra anode film resistance (ageing), Ohm m^2.
    #[arg(long, default_value_t = 0.0)]
    pub film_resistance_ohm_m2: f64,
    /// Heat-generation factor (ageing), 1 = nominal.
    #[arg(long, default_value_t = 1.0)]
    pub heat_factor: f64,
    /// The form of the model's output equations: `paper` (the paper's SPMeT) or
    /// `pybamm-spme` (PyBaMM 26's SPMe with lumped thermal); without it, the parameter
    /// file's own `[model_form]`, which is the paper's unless the file says otherwise.
    #[arg(long)]
    pub model_form: Option<String>,
    /// Radial intervals of each particle [default: the model form's grid: 20 for the
    /// paper's, 80 with any PyBaMM term].
    #[arg(long)]
    pub particle_intervals: Option<usize>,
    /// Electrolyte intervals in anode, separator and cathode, A,S,C [default: the model
    /// form's grid: 10,5,10 for the paper's, 80,40,80 with any PyBaMM term].
    #[arg(long, value_parser = parse_intervals)]
    pub electrolyte_intervals: Option<[usize; 3]>,
    /// Largest internal sub-step of the solver, s.
    #[arg(long, default_value_t = battery_model::spmet::DEFAULT_MAX_SUBSTEP_S)]
    pub max_substep_s: f64,
    /// Also write the 61 physical states (solid nodes, electrolyte nodes, T) per row.
    #[arg(long)]
    pub states: bool,
    /// Output CSV: t_s,current_a,voltage_v,temp_k,soc, then the other outputs.
    #[arg(long)]
    pub out: PathBuf,
    /// Also draw current, voltage, temperature and SOC against time into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Earlier trajectory CSVs (from --out) to draw beside this run in the --plot PNG, each
    /// labelled with its file name (repeatable).
    #[arg(long, requires = "plot", conflicts_with = "series")]
    pub compare: Vec<PathBuf>,
    /// Charge a series string of this many cells with one current (every limit on every
    /// cell; done when the lowest-SOC cell reaches the target). The cells are drawn as the
    /// plant draws a string pack's with the same spread and --seed; the CSV holds the
    /// string's voltage and its cells' spread, and the plot the worst and the best cell.
    #[arg(long, default_value_t = 1)]
    pub series: u32,
    /// Relative half-width of the cells' solid-diffusivity spread (e.g. 0.05 = +-5 %).
    #[arg(long, default_value_t = 0.0)]
    pub diffusivity_spread: f64,
    /// Relative half-width of the cells' heat-generation spread.
    #[arg(long, default_value_t = 0.0)]
    pub heat_spread: f64,
    /// Half-width of the cells' film-resistance spread (both electrodes), Ohm m^2.
    #[arg(long, default_value_t = 0.0)]
    pub film_resistance_spread_ohm_m2: f64,
    /// Thermal conductance between neighbouring cells of the string, W/K.
    #[arg(long, default_value_t = 0.0)]
    pub coupling_w_per_k: f64,
    /// Seed of the cells' spread.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Parses `A,S,C` interval counts.
fn parse_intervals(s: &str) -> Result<[usize; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let bad = || format!("expected three counts A,S,C (e.g. 10,5,10), got '{s}'");
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut out = [0; 3];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p.trim().parse().map_err(|_| bad())?;
    }
    Ok(out)
}

/// Refuses `--name v` unless `v` is finite and `ok`; `expected` says what is allowed.
pub(crate) fn check(name: &str, v: f64, ok: bool, expected: &str) -> Result<()> {
    if !v.is_finite() || !ok {
        bail!("--{name} {v} is out of range: {expected}");
    }
    Ok(())
}

/// Runs the simulation and prints its one-line summary.
pub fn run(a: SimulateArgs) -> Result<()> {
    check_args(&a)?;
    let (model, cfg, protocol, limits) = setting(&a)?;
    let model = Arc::new(model);
    let string = a.series > 1
        || a.diffusivity_spread != 0.0
        || a.heat_spread != 0.0
        || a.film_resistance_spread_ohm_m2 != 0.0;
    if string {
        return run_string(&a, model, cfg, &protocol, limits);
    }
    let runner = Runner::new(&model, cfg, a.soc0, a.t0_k).map_err(anyhow::Error::msg)?;
    let traj = runner.run(&protocol, limits, a.dt, a.max_time_s, a.states);
    csv_io::write_trajectory(&traj, &a.out)?;
    plot_single(&a, &traj, limits)?;
    println!("{}", traj.summary(&limits));
    Ok(())
}

/// Checks every number of the command line, naming the flag at fault.
fn check_args(a: &SimulateArgs) -> Result<()> {
    let c_rate_ok = (0.0..=10.0).contains(&a.c_rate);
    check("c-rate", a.c_rate, c_rate_ok, "must lie in [0, 10]")?;
    check(
        "dt",
        a.dt,
        a.dt > 0.0 && a.dt <= MAX_CONTROL_STEP_S,
        &format!("must lie in (0, {MAX_CONTROL_STEP_S}] s"),
    )?;
    check(
        "max-time-s",
        a.max_time_s,
        a.max_time_s > 0.0,
        "must be > 0 s",
    )?;
    let substep_ok = a.max_substep_s > 0.0;
    check(
        "max-substep-s",
        a.max_substep_s,
        substep_ok,
        "must be > 0 s",
    )?;
    let unit = (0.0..=1.0).contains(&a.soc_target);
    check("soc-target", a.soc_target, unit, "must lie in [0, 1]")?;
    check(
        "soc0",
        a.soc0,
        (0.0..=1.0).contains(&a.soc0),
        "must lie in [0, 1]",
    )?;
    check("v-max", a.v_max, a.v_max > 0.0, "must be > 0 V")?;
    check(
        "v-min",
        a.v_min,
        a.v_min > 0.0 && a.v_min < a.v_max,
        "must lie in (0, --v-max) V",
    )?;
    check("t-max-k", a.t_max_k, a.t_max_k > 0.0, "must be > 0 K")?;
    let (lo_t, hi_t) = spmet::TEMP_RANGE_K;
    let temps = format!("must lie in [{lo_t}, {hi_t}] K");
    for (name, t) in [("t0-k", a.t0_k), ("ambient-k", a.ambient_k)] {
        check(name, t, (lo_t..=hi_t).contains(&t), &temps)?;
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
    Ok(())
}

/// The model, the cell, the protocol and the limits the command line asks for.
fn setting(a: &SimulateArgs) -> Result<(Model, CellConfig, Protocol, Limits)> {
    let params = parameter_set(a.params.as_deref(), a.model_form.as_deref())?;
    let form_grid = Grid::for_form(&params.model_form);
    let particle = a.particle_intervals.unwrap_or(form_grid.particle_n);
    let grid = Grid {
        particle_n: particle,
        particle_p: particle,
        electrolyte: a.electrolyte_intervals.unwrap_or(form_grid.electrolyte),
    };
    let model = Model::new(params, grid)
        .map_err(anyhow::Error::msg)?
        .with_max_substep_s(a.max_substep_s);
    let ageing = Ageing {
        film_resistance_n_ohm_m2: a.film_resistance_ohm_m2,
        heat_generation_factor: a.heat_factor,
        ..Ageing::default()
    };
    ageing.validate().map_err(anyhow::Error::msg)?;
    let cfg = CellConfig {
        ageing,
        ambient_temp_k: a.ambient_k,
    };
    let protocol = match a.protocol {
        ProtocolArg::Cc => Protocol::ConstantCurrent,
        ProtocolArg::Cccv => Protocol::ConstantCurrentConstantVoltage,
        ProtocolArg::Governor => Protocol::Governor,
        ProtocolArg::Profile => {
            let path = a
                .profile
                .as_ref()
                .context("--protocol profile needs --profile FILE")?;
            Protocol::Profile(csv_io::read_profile(path)?)
        }
        ProtocolArg::Discharge => Protocol::Discharge { cutoff_v: a.v_min },
    };
    let limits = Limits {
        max_current_a: a.c_rate * model.one_c_a(),
        v_max: a.v_max,
        t_max_k: a.t_max_k,
        min_plating_overpotential_v: a.plating_limit_v,
        soc_target: a.soc_target,
    };
    Ok((model, cfg, protocol, limits))
}

/// The parameter set of `--params` (the built-in nmc-pouch without it) in the form of
/// `--model-form` (the file's own without it).
pub(crate) fn parameter_set(
    file: Option<&std::path::Path>,
    model_form: Option<&str>,
) -> Result<ParameterSet> {
    let mut params = match file {
        Some(p) => ParameterSet::from_any_file(p)?,
        None => ParameterSet::nmc_pouch(),
    };
    if let Some(form) = model_form {
        params.model_form =
            ModelForm::preset(form).map_err(|e| anyhow::anyhow!("--model-form: {e}"))?;
    }
    Ok(params)
}

/// The plot of a single cell's run (`--plot`), beside earlier runs (`--compare`).
fn plot_single(a: &SimulateArgs, traj: &Trajectory, limits: Limits) -> Result<()> {
    if let Some(png) = &a.plot {
        let plating = a
            .plating_limit_v
            .map_or(String::new(), |v| format!(", plating >= {v} V"));
        let title = format!(
            "{:?} charge, {} C max, SOC {} -> {}, ambient {} K{plating}",
            a.protocol, a.c_rate, a.soc0, a.soc_target, a.ambient_k
        );
        if a.compare.is_empty() {
            // One run: its background shaded by what bounded the current.
            plot::trajectory_png(png, &title, traj, limits)?;
        } else {
            let label = |p: &PathBuf| {
                p.file_stem()
                    .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
            };
            let mut runs = vec![(label(&a.out), traj.samples.clone())];
            for path in &a.compare {
                runs.push((label(path), csv_io::read_trajectory(path)?));
            }
            let series: Vec<plot::Series<'_>> = runs
                .iter()
                .map(|(label, samples)| plot::Series { label, samples })
                .collect();
            plot::trajectories_png(png, &title, &series, Some(limits))?;
        }
    }
    Ok(())
}

/// Charges a series string of `a.series` cells of `cell` with their spread drawn as the
/// plant draws a string pack's (same settings, same seed).
fn run_string(
    a: &SimulateArgs,
    model: Arc<Model>,
    cell: CellConfig,
    protocol: &Protocol,
    limits: Limits,
) -> Result<()> {
    anyhow::ensure!(a.series >= 1, "--series must be at least 1");
    anyhow::ensure!(
        !a.states,
        "--states records one cell; it does not go with a string"
    );
    let mut pack = PackConfig::new(model.clone(), "simulate", a.series as usize);
    pack.strings = Some(SeriesStrings {
        coupling_w_per_k: a.coupling_w_per_k,
        ..SeriesStrings::of(a.series as usize)
    });
    pack.variation = Variation {
        diffusivity_scale_spread: a.diffusivity_spread,
        heat_generation_spread: a.heat_spread,
        film_resistance_spread_ohm_m2: a.film_resistance_spread_ohm_m2,
    };
    pack.ageing = vec![cell.ageing];
    pack.ambient_temp_k = cell.ambient_temp_k;
    pack.initial = InitialSpec::Fixed(vec![CellStart {
        start: Start::Soc(a.soc0),
        temp_k: Some(a.t0_k),
    }]);
    pack.seed = a.seed;
    // The plant's checks, with its field names mapped onto the flags.
    let flags = |e: String| {
        anyhow::anyhow!(e
            .replace("variation.diffusivity_scale_spread", "--diffusivity-spread")
            .replace("variation.heat_generation_spread", "--heat-spread")
            .replace(
                "variation.film_resistance_spread_ohm_m2",
                "--film-resistance-spread-ohm-m2"
            )
            .replace(
                "topology.coupling_conductance_w_per_k",
                "--coupling-w-per-k"
            ))
    };
    let pack = Pack::new(pack).map_err(|e| flags(e.0))?;
    let runner = Runner::string(
        &model,
        pack.unit_cells(0),
        a.coupling_w_per_k,
        StringTermination::LowestSoc,
    );
    let traj = runner.run(protocol, limits, a.dt, a.max_time_s, false);
    csv_io::write_string_trajectory(&traj, &a.out)?;
    if let Some(png) = &a.plot {
        let title = format!(
            "{:?}, {} cells in series, {}C max, SOC {} -> {}, spread D {} / heat {} / R_f {}, seed {}",
            a.protocol,
            a.series,
            a.c_rate,
            a.soc0,
            a.soc_target,
            a.diffusivity_spread,
            a.heat_spread,
            a.film_resistance_spread_ohm_m2,
            a.seed
        );
        plot::string_png(png, &title, &traj, limits)?;
    }
    println!("{}", traj.string_summary());
    Ok(())
}

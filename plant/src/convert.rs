//! Conversions between `battery.v1` messages and plant types, with validation: a message
//! that cannot become a plant type is an [`InvalidRequest`] that names the field.

use crate::config::{self, AgeOnReset, LifeOptions, MAX_CONTROL_STEP_S};
use crate::{
    CellStart, InitialSpec, InvalidRequest, Measurements, Noise, ObservationMode, PackConfig,
    SeriesStrings, Start, StepResult, StringObservation, StringTermination, Variation,
};
use battery_model::degradation::{PlatingLaw, PlatingSite, SeiLaw};
use battery_model::forms::ModelForm;
use battery_model::{Ageing, Grid, Model, ParameterSet};
use battery_proto::v1 as pb;
use std::sync::Arc;

fn invalid(msg: impl Into<String>) -> InvalidRequest {
    InvalidRequest(msg.into())
}

/// The plant's observation mode for a protocol value.
pub fn observation_mode(value: i32) -> Result<ObservationMode, InvalidRequest> {
    match pb::ObservationMode::try_from(value) {
        Ok(pb::ObservationMode::Unspecified | pb::ObservationMode::Reduced) => {
            Ok(ObservationMode::Reduced)
        }
        Ok(pb::ObservationMode::Full) => Ok(ObservationMode::Full),
        Ok(pb::ObservationMode::Outputs) => Ok(ObservationMode::Outputs),
        Err(_) => Err(invalid(format!("observation: unknown mode {value}"))),
    }
}

fn observation_value(mode: ObservationMode) -> pb::ObservationMode {
    match mode {
        ObservationMode::Full => pb::ObservationMode::Full,
        ObservationMode::Reduced => pb::ObservationMode::Reduced,
        ObservationMode::Outputs => pb::ObservationMode::Outputs,
    }
}

/// Series strings from the protocol's topology; `None` for independent cells (unset, or
/// cells_per_string 0, with nothing else set).
pub fn series_strings(t: Option<&pb::Topology>) -> Result<Option<SeriesStrings>, InvalidRequest> {
    let Some(t) = t else { return Ok(None) };
    let termination = match pb::StringTermination::try_from(t.termination) {
        Ok(pb::StringTermination::Unspecified | pb::StringTermination::LowestSoc) => {
            StringTermination::LowestSoc
        }
        Ok(pb::StringTermination::MeanSoc) => StringTermination::MeanSoc,
        Err(_) => {
            return Err(invalid(format!(
                "topology.termination: unknown value {}",
                t.termination
            )))
        }
    };
    let observation = match pb::StringObservation::try_from(t.string_observation) {
        Ok(pb::StringObservation::Unspecified | pb::StringObservation::Bms) => {
            StringObservation::Bms
        }
        Ok(pb::StringObservation::EveryCell) => StringObservation::EveryCell,
        Err(_) => {
            return Err(invalid(format!(
                "topology.string_observation: unknown value {}",
                t.string_observation
            )))
        }
    };
    if t.cells_per_string == 0 {
        let defaults = termination == StringTermination::LowestSoc
            && observation == StringObservation::Bms
            && t.coupling_conductance_w_per_k == 0.0;
        return if defaults {
            Ok(None)
        } else {
            Err(invalid(
                "topology: termination, string_observation and coupling_conductance_w_per_k need cells_per_string >= 1",
            ))
        };
    }
    Ok(Some(SeriesStrings {
        cells_per_string: t.cells_per_string as usize,
        termination,
        observation,
        coupling_w_per_k: t.coupling_conductance_w_per_k,
    }))
}

fn topology_value(s: &SeriesStrings) -> pb::Topology {
    pb::Topology {
        cells_per_string: s.cells_per_string as u32,
        termination: match s.termination {
            StringTermination::LowestSoc => pb::StringTermination::LowestSoc,
            StringTermination::MeanSoc => pb::StringTermination::MeanSoc,
        } as i32,
        string_observation: match s.observation {
            StringObservation::Bms => pb::StringObservation::Bms,
            StringObservation::EveryCell => pb::StringObservation::EveryCell,
        } as i32,
        coupling_conductance_w_per_k: s.coupling_w_per_k,
    }
}

fn range(r: &pb::Range) -> (f64, f64) {
    (r.min, r.max)
}

fn range_value((min, max): (f64, f64)) -> pb::Range {
    pb::Range { min, max }
}

/// Initial conditions from the protocol; `None` when the message is absent.
pub fn initial_spec(
    msg: Option<&pb::InitialConditions>,
) -> Result<Option<InitialSpec>, InvalidRequest> {
    let Some(kind) = msg.and_then(|m| m.kind.as_ref()) else {
        return Ok(None);
    };
    Ok(Some(match kind {
        pb::initial_conditions::Kind::Fixed(f) => {
            let cells = f
                .cells
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let start = match c.start {
                        Some(pb::cell_initial::Start::Soc(s)) => Start::Soc(s),
                        Some(pb::cell_initial::Start::OcvV(v)) => Start::OcvV(v),
                        None => {
                            return Err(invalid(format!(
                                "initial.fixed.cells[{i}] needs soc or ocv_v"
                            )))
                        }
                    };
                    Ok(CellStart {
                        start,
                        temp_k: c.temp_k,
                    })
                })
                .collect::<Result<Vec<_>, InvalidRequest>>()?;
            InitialSpec::Fixed(cells)
        }
        pb::initial_conditions::Kind::Random(r) => {
            let start = match &r.start {
                Some(pb::random_initial::Start::Soc(s)) => (Start::Soc(s.min), Start::Soc(s.max)),
                Some(pb::random_initial::Start::OcvV(s)) => {
                    (Start::OcvV(s.min), Start::OcvV(s.max))
                }
                None => return Err(invalid("initial.random needs a soc or an ocv_v range")),
            };
            InitialSpec::Random {
                start,
                temp_k: r.temp_k.as_ref().map(range),
            }
        }
    }))
}

/// The model's ageing of a protocol `Ageing` (unset factors are 1).
pub fn ageing(a: &pb::Ageing) -> Ageing {
    Ageing {
        film_resistance_n_ohm_m2: a.film_resistance_n_ohm_m2,
        film_resistance_p_ohm_m2: a.film_resistance_p_ohm_m2,
        heat_generation_factor: a.heat_generation_factor.unwrap_or(1.0),
        lithium_inventory_loss: a.lithium_inventory_loss,
        active_material_loss_n: a.active_material_loss_n,
        active_material_loss_p: a.active_material_loss_p,
        diffusivity_scale: a.diffusivity_scale.unwrap_or(1.0),
    }
}

/// The number of cells a create request asks for, checked before anything is built.
pub fn num_cells(req: &pb::CreatePackRequest) -> Result<usize, InvalidRequest> {
    let num_cells = req.num_cells as usize;
    config::validate_num_cells(num_cells).map_err(invalid)?;
    Ok(num_cells)
}

/// The model form a request asks for; `None`: the parameter set's own.
pub fn model_form(value: i32) -> Result<Option<ModelForm>, InvalidRequest> {
    match pb::ModelForm::try_from(value) {
        Ok(pb::ModelForm::Unspecified) => Ok(None),
        Ok(pb::ModelForm::Paper) => Ok(Some(ModelForm::PAPER)),
        Ok(pb::ModelForm::PybammSpme) => Ok(Some(ModelForm::PYBAMM_SPME)),
        Err(_) => Err(invalid(format!("model_form: unknown value {value}"))),
    }
}

/// The protocol's name of a model form (UNSPECIFIED for a mix of terms that is no preset).
pub fn model_form_value(form: &ModelForm) -> pb::ModelForm {
    match form.preset_name() {
        Some("paper") => pb::ModelForm::Paper,
        Some("pybamm-spme") => pb::ModelForm::PybammSpme,
        _ => pb::ModelForm::Unspecified,
    }
}

/// The parameter set's name and the model of a create request, on the grid of its form:
/// the shared `nmc_pouch` when it asks for the built-in set in the paper's form.
fn model(
    req: &pb::CreatePackRequest,
    nmc_pouch: &Arc<Model>,
) -> Result<(String, Arc<Model>), InvalidRequest> {
    use pb::create_pack_request::Parameters;
    let form = model_form(req.model_form)?;
    let (name, mut params) = match &req.parameters {
        None => ("nmc-pouch".to_string(), None),
        Some(Parameters::ParameterSet(name)) if name == "nmc-pouch" || name.is_empty() => {
            ("nmc-pouch".to_string(), None)
        }
        Some(Parameters::ParameterSet(name)) => {
            let params =
                ParameterSet::builtin(name).map_err(|e| invalid(format!("parameter_set: {e}")))?;
            (name.clone(), Some(params))
        }
        Some(Parameters::ParametersToml(text)) => {
            let params = ParameterSet::from_toml(text)
                .map_err(|e| invalid(format!("parameters_toml: {e}")))?;
            (params.name.clone(), Some(params))
        }
        Some(Parameters::ParametersBpxJson(text)) => {
            let params = ParameterSet::from_bpx_json(text)
                .map_err(|e| invalid(format!("parameters_bpx_json: {e}")))?;
            (params.name.clone(), Some(params))
        }
    };
    if params.is_none()
        && matches!(form, None | Some(ModelForm::PAPER))
        && req.degradation.is_none()
    {
        return Ok((name, nmc_pouch.clone()));
    }
    let mut params = params.take().unwrap_or_else(ParameterSet::nmc_pouch);
    if let Some(form) = form {
        params.model_form = form;
    }
    if let Some(d) = &req.degradation {
        side_reactions(d, &mut params)?;
    }
    let grid = Grid::for_form(&params.model_form);
    Ok((name, Arc::new(Model::new(params, grid).map_err(invalid)?)))
}

/// Applies a request's side reactions (laws, site, acceleration) to `params`: what the
/// plant's packs run, and what a client builds its own copy of the cell with.
pub fn side_reactions(
    d: &pb::Degradation,
    params: &mut ParameterSet,
) -> Result<(), InvalidRequest> {
    let p = &mut params.degradation;
    fn values<T: Copy>(named: &[(T, &str)]) -> Vec<T> {
        named.iter().map(|(v, _)| *v).collect()
    }
    let (seis, platings, sites) = (
        values(SeiLaw::NAMES),
        values(PlatingLaw::NAMES),
        values(PlatingSite::NAMES),
    );
    if let Some(law) = from_wire(d.sei, "degradation.sei", &seis, sei_law_value)? {
        p.sei = law;
    }
    if let Some(law) = from_wire(
        d.plating,
        "degradation.plating",
        &platings,
        plating_law_value,
    )? {
        p.plating = law;
    }
    let field = "degradation.plating_site";
    if let Some(site) = from_wire(d.plating_site, field, &sites, plating_site_value)? {
        p.plating_site = site;
    }
    if let Some(x) = d.acceleration {
        if !(x.is_finite() && x > 0.0 && x <= 1e6) {
            return Err(invalid(format!(
                "degradation.acceleration must lie in (0, 1e6], got {x}"
            )));
        }
        p.acceleration = x;
    }
    Ok(())
}

/// The value among `all` whose wire value (`to_wire`) is `value`; `None` for 0, the
/// protocol's UNSPECIFIED; refused, naming `field`, when it is none of them.
fn from_wire<T: Copy, W: Into<i32>>(
    value: i32,
    field: &str,
    all: &[T],
    to_wire: fn(T) -> W,
) -> Result<Option<T>, InvalidRequest> {
    if value == 0 {
        return Ok(None);
    }
    all.iter()
        .copied()
        .find(|&v| to_wire(v).into() == value)
        .map(Some)
        .ok_or_else(|| invalid(format!("{field}: unknown value {value}")))
}

/// What a reset does to a cell's age, for a protocol value; `None`: the pack's own.
pub fn age_on_reset(value: i32, field: &str) -> Result<Option<AgeOnReset>, InvalidRequest> {
    let all = [AgeOnReset::Fresh, AgeOnReset::Keep, AgeOnReset::Cycle];
    from_wire(value, field, &all, age_on_reset_value)
}

/// The pack's treatment of aged cells from a request's `degradation`.
fn life_options(d: Option<&pb::Degradation>, one_c_a: f64) -> Result<LifeOptions, InvalidRequest> {
    let mut life = LifeOptions::new(one_c_a);
    let Some(d) = d else {
        return Ok(life);
    };
    if let Some(age) = age_on_reset(d.on_reset, "degradation.on_reset")? {
        life.on_reset = age;
    }
    if let Some(c) = d.discharge_c_rate {
        life.discharge_current_a = c * one_c_a;
    }
    life.rest_s = d.rest_s.unwrap_or(life.rest_s);
    life.cutoff_voltage_v = d.cutoff_voltage_v.unwrap_or(life.cutoff_voltage_v);
    Ok(life)
}

/// A SEI law to the wire.
pub fn sei_law_value(law: SeiLaw) -> pb::SeiLaw {
    match law {
        SeiLaw::None => pb::SeiLaw::None,
        SeiLaw::ReactionLimited => pb::SeiLaw::ReactionLimited,
        SeiLaw::SolventDiffusionLimited => pb::SeiLaw::SolventDiffusionLimited,
    }
}

/// A plating law to the wire.
pub fn plating_law_value(law: PlatingLaw) -> pb::PlatingLaw {
    match law {
        PlatingLaw::None => pb::PlatingLaw::None,
        PlatingLaw::Irreversible => pb::PlatingLaw::Irreversible,
        PlatingLaw::PartiallyReversible => pb::PlatingLaw::PartiallyReversible,
    }
}

/// A plating site to the wire.
pub fn plating_site_value(site: PlatingSite) -> pb::PlatingSite {
    match site {
        PlatingSite::Separator => pb::PlatingSite::Separator,
        PlatingSite::ElectrodeAverage => pb::PlatingSite::ElectrodeAverage,
    }
}

/// What a reset does to a cell's age, to the wire.
pub fn age_on_reset_value(age: AgeOnReset) -> pb::AgeOnReset {
    match age {
        AgeOnReset::Fresh => pb::AgeOnReset::Fresh,
        AgeOnReset::Keep => pb::AgeOnReset::Keep,
        AgeOnReset::Cycle => pb::AgeOnReset::Cycle,
    }
}

/// The side reactions in effect and the pack's treatment of aged cells, to the wire.
fn degradation_value(cfg: &PackConfig) -> pb::Degradation {
    let d = &cfg.model.params().degradation;
    let life = &cfg.life;
    pb::Degradation {
        sei: sei_law_value(d.sei) as i32,
        plating: plating_law_value(d.plating) as i32,
        plating_site: plating_site_value(d.plating_site) as i32,
        acceleration: Some(d.acceleration),
        on_reset: age_on_reset_value(life.on_reset) as i32,
        discharge_c_rate: Some(life.discharge_current_a / cfg.model.one_c_a()),
        rest_s: Some(life.rest_s),
        cutoff_voltage_v: Some(life.cutoff_voltage_v),
    }
}

/// A validated pack configuration from a create request; `nmc_pouch` is the built-in
/// model, shared by every pack that names it (or names none).
pub fn pack_config(
    req: &pb::CreatePackRequest,
    nmc_pouch: &Arc<Model>,
) -> Result<PackConfig, InvalidRequest> {
    let num_cells = num_cells(req)?;
    let (name, model) = model(req, nmc_pouch)?;
    let mut cfg = PackConfig::new(model, &name, num_cells);
    if let Some(t) = req.ambient_temp_k {
        cfg.ambient_temp_k = t;
    }
    cfg.ambient_temp_k_range = req.ambient_temp_k_range.as_ref().map(range);
    cfg.observe_ambient = req.observe_ambient;
    cfg.observe_capacity = req.observe_capacity;
    if let Some(dt) = req.control_step_s {
        let max = MAX_CONTROL_STEP_S;
        if !(dt.is_finite() && dt > 0.0 && dt <= max) {
            return Err(invalid(format!(
                "control_step_s must lie in (0, {max}] s, got {dt}"
            )));
        }
        cfg.control_step_s = dt;
        cfg.max_steps = (config::DEFAULT_EPISODE_CAP_S / dt).ceil().max(1.0) as u32;
    }
    if let Some(l) = &req.current_limits {
        cfg.min_current_a = l.min_current_a.unwrap_or(cfg.min_current_a);
        cfg.max_current_a = l.max_current_a.unwrap_or(cfg.max_current_a);
    }
    if let Some(c) = &req.constraints {
        cfg.max_voltage_v = c.max_voltage_v.unwrap_or(cfg.max_voltage_v);
        cfg.max_temp_k = c.max_temp_k.unwrap_or(cfg.max_temp_k);
        cfg.min_plating_overpotential_v = c.min_plating_overpotential_v;
        cfg.bms_current_limit = c.bms_current_limit;
    }
    cfg.soc_target = req.soc_target.unwrap_or(cfg.soc_target);
    cfg.land_on_soc_target = req.land_on_soc_target;
    cfg.max_steps = req.max_steps.unwrap_or(cfg.max_steps);
    if let Some(w) = &req.reward {
        let r = &mut cfg.reward;
        r.step_reward = w.step_reward.unwrap_or(r.step_reward);
        r.voltage_weight_per_v = w.voltage_weight_per_v.unwrap_or(r.voltage_weight_per_v);
        r.temp_weight_per_k = w.temp_weight_per_k.unwrap_or(r.temp_weight_per_k);
        r.fault_reward = w.fault_reward.unwrap_or(r.fault_reward);
        r.plating_weight_per_v = w.plating_weight_per_v.unwrap_or(r.plating_weight_per_v);
        r.lithium_loss_weight_per_ah = w
            .lithium_loss_weight_per_ah
            .unwrap_or(r.lithium_loss_weight_per_ah);
    }
    cfg.life = life_options(req.degradation.as_ref(), cfg.model.one_c_a())?;
    cfg.observation = observation_mode(req.observation)?;
    if let Some(n) = &req.noise {
        cfg.noise = Noise {
            voltage_std_v: n.voltage_std_v,
            temp_std_k: n.temp_std_k,
            soc_std: n.soc_std,
        };
    }
    if let Some(v) = &req.variation {
        cfg.variation = Variation {
            diffusivity_scale_spread: v.diffusivity_scale_spread,
            heat_generation_spread: v.heat_generation_spread,
            film_resistance_spread_ohm_m2: v.film_resistance_spread_ohm_m2,
        };
    }
    cfg.ageing = req.ageing.iter().map(ageing).collect();
    if let Some(spec) = initial_spec(req.initial.as_ref())? {
        cfg.initial = spec;
    }
    cfg.auto_reset = req.auto_reset;
    cfg.seed = req.seed;
    cfg.first_cell_index = req.first_cell_index.map(u64::from);
    cfg.strings = series_strings(req.topology.as_ref())?;
    cfg.validate().map_err(invalid)?;
    Ok(cfg)
}

/// The effective settings of a pack.
pub fn pack_info(id: &str, cfg: &PackConfig) -> pb::PackInfo {
    pb::PackInfo {
        pack_id: id.to_string(),
        num_cells: cfg.num_cells as u32,
        parameter_set: cfg.parameter_set.clone(),
        observation: observation_value(cfg.observation) as i32,
        observation_size: cfg.observation_size() as u32,
        control_step_s: cfg.control_step_s,
        one_c_current_a: cfg.model.one_c_a(),
        min_current_a: cfg.min_current_a,
        max_current_a: cfg.max_current_a,
        max_voltage_v: cfg.max_voltage_v,
        max_temp_k: cfg.max_temp_k,
        soc_target: cfg.soc_target,
        max_steps: cfg.max_steps,
        ambient_temp_k: cfg.ambient_temp_k,
        auto_reset: cfg.auto_reset,
        step_reward: cfg.reward.step_reward,
        voltage_weight_per_v: cfg.reward.voltage_weight_per_v,
        temp_weight_per_k: cfg.reward.temp_weight_per_k,
        fault_reward: cfg.reward.fault_reward,
        min_plating_overpotential_v: cfg.min_plating_overpotential_v,
        plating_weight_per_v: cfg.reward.plating_weight_per_v,
        ambient_temp_k_range: cfg.ambient_temp_k_range.map(range_value),
        observe_ambient: cfg.observe_ambient,
        topology: cfg.strings.as_ref().map(topology_value),
        num_strings: cfg.strings.map_or(0, |_| cfg.num_units() as u32),
        first_cell_index: cfg.first_cell_index.map(|i| i as u32),
        model_form: model_form_value(&cfg.model.params().model_form) as i32,
        state_size: cfg.model.state_len() as u32,
        degradation: Some(degradation_value(cfg)),
        lithium_loss_weight_per_ah: cfg.reward.lithium_loss_weight_per_ah,
        observe_capacity: cfg.observe_capacity,
        bms_current_limit: cfg.bms_current_limit,
        land_on_soc_target: cfg.land_on_soc_target,
    }
}

/// Measurements to the wire.
pub fn measurements(m: Measurements) -> pb::Measurements {
    pb::Measurements {
        voltage_v: m.voltage_v,
        temp_k: m.temp_k,
        soc: m.soc,
        current_a: m.current_a,
        plating_overpotential_v: m.plating_overpotential_v,
        voltage_violation_v: m.voltage_violation_v,
        temp_violation_k: m.temp_violation_k,
        episode_time_s: m.episode_time_s,
        charge_time_s: m.charge_time_s,
        episode_steps: m.episode_steps,
        plating_violation_v: m.plating_violation_v,
        ambient_temp_k: m.ambient_temp_k,
        string_voltage_v: m.string_voltage_v,
        capacity_ah: m.capacity_ah,
        lithium_lost_step_ah: m.lithium_lost_step_ah,
        lithium_lost_ah: m.lithium_lost_ah,
        sei_lithium_ah: m.sei_lithium_ah,
        plated_lithium_ah: m.plated_lithium_ah,
        dead_lithium_ah: m.dead_lithium_ah,
        film_resistance_ohm_m2: m.film_resistance_ohm_m2,
    }
}

/// A step result to the wire.
pub fn step_response(pack_id: &str, observation_size: usize, r: StepResult) -> pb::StepResponse {
    let status = r
        .faulted
        .iter()
        .map(|&f| if f { pb::CellStatus::Faulted } else { pb::CellStatus::Ok } as i32)
        .collect();
    pb::StepResponse {
        pack_id: pack_id.to_string(),
        step: r.step,
        observation_size: observation_size as u32,
        observations: r.observations,
        rewards: r.rewards,
        terminated: r.terminated,
        truncated: r.truncated,
        status,
        faults: r
            .faults
            .into_iter()
            .map(|(cell, reason)| pb::CellFault {
                cell: cell as u32,
                reason,
            })
            .collect(),
        measurements: Some(measurements(r.measurements)),
        reset_cells: r.reset_cells.into_iter().map(|c| c as u32).collect(),
        final_observations: r.final_observations,
        // Filled in by the handler, which holds the clock.
        timing: None,
    }
}

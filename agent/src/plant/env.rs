//! A pack on the plant server as a vectorised environment, stepped in lock-step over the
//! `StepStream` stream; observation normalisation and action scaling live here.

use crate::config::{ObsMode, TrainConfig};
use anyhow::{Context, Result};
use battery_proto::credentials::Credentials;
use battery_proto::transport::PlantChannel;
use battery_proto::v1 as pb;
use pb::plant_service_client::PlantServiceClient;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

/// Where each block of a full observation sits and how it is scaled, taken from the model
/// the server runs: the node counts follow its grid, the maxima its parameter set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FullLayout {
    /// Interior radial nodes of an anode particle.
    pub anode_nodes: usize,
    /// Interior radial nodes of a cathode particle.
    pub cathode_nodes: usize,
    /// Interior electrolyte nodes across the cell.
    pub electrolyte_nodes: usize,
    /// Anode maximum solid concentration, mol/m^3.
    pub anode_max_mol_m3: f64,
    /// Cathode maximum solid concentration, mol/m^3.
    pub cathode_max_mol_m3: f64,
    /// Initial salt concentration, mol/m^3.
    pub electrolyte_initial_mol_m3: f64,
    /// States after the temperature: lithium in SEI, plated and dead (mol per m^3 of
    /// anode), when the cell ages; else none.
    pub degradation_states: usize,
}

impl FullLayout {
    /// The layout of `model`'s physical state vector (see `Model::physical_state`).
    pub fn of(model: &battery_model::Model) -> Self {
        let (grid, p) = (model.grid(), model.params());
        let (anode_nodes, cathode_nodes) = (grid.particle_n - 1, grid.particle_p - 1);
        Self {
            anode_nodes,
            cathode_nodes,
            electrolyte_nodes: model.temp_index() - anode_nodes - cathode_nodes,
            degradation_states: model.state_len() - 1 - model.temp_index(),
            anode_max_mol_m3: p.anode.max_concentration_mol_m3,
            cathode_max_mol_m3: p.cathode.max_concentration_mol_m3,
            electrolyte_initial_mol_m3: p.electrolyte.initial_concentration_mol_m3,
        }
    }

    /// Length of a full observation.
    pub fn len(&self) -> usize {
        self.anode_nodes + self.cathode_nodes + self.electrolyte_nodes + 1 + self.degradation_states
    }
}

/// Turns the server's physical observations into the networks' inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observer {
    /// Observation mode.
    pub mode: ObsMode,
    /// Full-state layout (used by `ObsMode::Full`).
    pub layout: FullLayout,
    /// Whether each observation ends with the cell's ambient temperature, K.
    pub ambient: bool,
    /// Whether the pack is of series strings, observed through their BMS view
    /// `[min_soc, mean_soc, max_voltage_v, max_temp_k]`.
    pub strings: bool,
    /// With the capacity observed (last, after any ambient): the cell's 1C charge, A h,
    /// that scales it.
    pub capacity_ah: Option<f64>,
}

impl Observer {
    /// The observer for `mode` on the agent's cell model (nmc-pouch on the default grid).
    pub fn new(mode: ObsMode, ambient: bool) -> Self {
        Self {
            mode,
            layout: FullLayout::of(&battery_model::Model::nmc_pouch()),
            ambient,
            strings: false,
            capacity_ah: None,
        }
    }

    /// The observer of a run's packs: its mode, its ambient, and its strings.
    pub fn for_run(cfg: &TrainConfig) -> Self {
        let model = match cfg.cell_model() {
            Ok(model) => model,
            // TrainConfig::validate builds this model before any run starts.
            Err(e) => panic!("the run's cell model, validated at load: {e}"),
        };
        Self {
            strings: cfg.series > 0,
            layout: FullLayout::of(&model),
            capacity_ah: cfg.observe_capacity().then(|| model.one_c_a()),
            ..Self::new(cfg.obs, cfg.observe_ambient())
        }
    }

    /// Length of one observation vector as the networks see it. On a string, `reduced` is
    /// the paper's reduced state taken from the worst cells, `[min_soc, max_temp_k]`, and
    /// `outputs` the whole BMS view.
    pub fn dim(&self) -> usize {
        let cell = match (self.mode, self.strings) {
            (ObsMode::Reduced, _) => 2,
            (ObsMode::Outputs, false) => 3,
            (ObsMode::Outputs, true) => battery_plant::string::BMS_VIEW_SIZE,
            (ObsMode::Full, _) => self.layout.len(),
        };
        cell + self.extras()
    }

    /// Values after a cell's (or string's) own: the ambient and the capacity, if observed.
    fn extras(&self) -> usize {
        usize::from(self.ambient) + usize::from(self.capacity_ah.is_some())
    }

    /// Length of one observation vector as the server sends it.
    pub fn raw_dim(&self) -> usize {
        if self.strings {
            battery_plant::string::BMS_VIEW_SIZE + self.extras()
        } else {
            self.dim()
        }
    }

    /// Scales observations (row-major) into roughly [-1, 1], appending to `out`, as the
    /// authors' code does for [SOC, V, T]: `SOC - 0.5`, `(V - 3.5) / 1.2`, `(T - 308) / 22`.
    /// Full states: solid concentrations `c / c_max - 0.5`, electrolyte `c / c_e0 - 1`, T,
    /// and an ageing cell's lithium in SEI, plated and dead as `c / c_max` of the anode.
    /// The ambient, when observed, is scaled like the cell temperature. A string's BMS view
    /// is scaled the same way, quantity by quantity.
    pub fn normalise(&self, raw: &[f64], out: &mut Vec<f32>) {
        let t = |k: f64| ((k - 308.0) / 22.0) as f32;
        let l = &self.layout;
        for o in raw.chunks_exact(self.raw_dim()) {
            match (self.mode, self.strings) {
                (ObsMode::Reduced, true) => out.extend_from_slice(&[(o[0] - 0.5) as f32, t(o[3])]),
                (ObsMode::Outputs, true) => out.extend_from_slice(&[
                    (o[0] - 0.5) as f32,
                    (o[1] - 0.5) as f32,
                    ((o[2] - 3.5) / 1.2) as f32,
                    t(o[3]),
                ]),
                (ObsMode::Reduced, false) => out.extend_from_slice(&[(o[0] - 0.5) as f32, t(o[1])]),
                (ObsMode::Outputs, false) => out.extend_from_slice(&[
                    (o[0] - 0.5) as f32,
                    ((o[1] - 3.5) / 1.2) as f32,
                    t(o[2]),
                ]),
                (ObsMode::Full, _) => {
                    let (anode, rest) = o.split_at(l.anode_nodes);
                    let (cathode, rest) = rest.split_at(l.cathode_nodes);
                    let (electrolyte, rest) = rest.split_at(l.electrolyte_nodes);
                    let (temp, degradation) = rest.split_at(1);
                    out.extend(anode.iter().map(|c| (c / l.anode_max_mol_m3 - 0.5) as f32));
                    out.extend(
                        cathode
                            .iter()
                            .map(|c| (c / l.cathode_max_mol_m3 - 0.5) as f32),
                    );
                    out.extend(
                        electrolyte
                            .iter()
                            .map(|c| (c / l.electrolyte_initial_mol_m3 - 1.0) as f32),
                    );
                    out.push(t(temp[0]));
                    // As shares of the anode's capacity: 0 fresh, a few % over a life.
                    let ageing = degradation.iter().take(l.degradation_states);
                    out.extend(ageing.map(|c| (c / l.anode_max_mol_m3) as f32));
                }
            }
            let last = o.len() - 1;
            if self.ambient {
                out.push(t(o[last - usize::from(self.capacity_ah.is_some())]));
            }
            if let Some(one_c_ah) = self.capacity_ah {
                // 0 at the 1C charge, -1 at 10 % below it.
                out.push(((o[last] / one_c_ah - 1.0) * 10.0) as f32);
            }
        }
    }
}

/// A pack being stepped over one stream.
pub struct PackEnv {
    client: PlantServiceClient<PlantChannel>,
    requests: mpsc::Sender<pb::StepRequest>,
    responses: tonic::Streaming<pb::StepResponse>,
    /// The pack's effective settings.
    pub info: pb::PackInfo,
}

/// A call the plant server did not answer because it, or the connection to it, went away
/// (or it no longer knows the pack): the pack is lost, and can be created again once the
/// server is back.
#[derive(Debug)]
pub struct PlantLost(pub String);

impl std::fmt::Display for PlantLost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PlantLost {}

/// Whether `error` is a lost plant (see [`PlantLost`]) rather than a refusal.
pub fn is_plant_lost(error: &anyhow::Error) -> bool {
    error.downcast_ref::<PlantLost>().is_some()
}

/// The error of a failed `call`: [`PlantLost`] when the server or the connection went away
/// (or, with `pack_known`, the pack is unknown to the server), else the status's message.
fn call_error(call: &str, status: tonic::Status, pack_known: bool) -> anyhow::Error {
    use tonic::Code;
    let lost = match status.code() {
        Code::Unavailable | Code::Unknown | Code::Cancelled => true,
        Code::NotFound => pack_known,
        _ => false,
    };
    if lost {
        PlantLost(format!(
            "{call}: {} ({:?})",
            status.message(),
            status.code()
        ))
        .into()
    } else {
        anyhow::anyhow!("{call}: {} ({:?})", status.message(), status.code())
    }
}

/// The plant server and what the agent presents to it.
#[derive(Debug, Clone)]
pub struct Server {
    /// `http://HOST:PORT`, `https://HOST:PORT` or `unix:PATH`.
    pub endpoint: String,
    /// The CA to trust for https and the bearer token.
    pub credentials: Credentials,
}

/// Connects to the plant server.
pub async fn connect(server: &Server) -> Result<PlantServiceClient<PlantChannel>> {
    let channel = battery_proto::transport::connect(&server.endpoint, &server.credentials)
        .await
        .context("cannot reach the plant server")?;
    Ok(PlantServiceClient::new(channel).max_decoding_message_size(256 << 20))
}

impl PackEnv {
    /// Creates a pack and opens its stream; returns the environment and first observations.
    pub async fn create(
        mut client: PlantServiceClient<PlantChannel>,
        req: pb::CreatePackRequest,
    ) -> Result<(Self, Vec<f64>)> {
        let created = client
            .create_pack(req)
            .await
            .map_err(|s| call_error("CreatePack", s, false))?
            .into_inner();
        let info = created.info.context("CreatePack returned no info")?;
        let (requests, rx) = mpsc::channel(1);
        let responses = client
            .step_stream(ReceiverStream::new(rx))
            .await
            .map_err(|s| call_error("StepStream", s, true))?
            .into_inner();
        Ok((
            Self {
                client,
                requests,
                responses,
                info,
            },
            created.observations,
        ))
    }

    /// Number of units the policy drives, one current each: strings, or cells.
    pub fn num_units(&self) -> usize {
        match self.info.num_strings {
            0 => self.info.num_cells as usize,
            strings => strings as usize,
        }
    }

    /// Cells per unit: the string length, or 1.
    pub fn cells_per_unit(&self) -> usize {
        self.info.num_cells as usize / self.num_units()
    }

    /// Charging current for an action in [-1, 1]: the tanh range mapped onto the pack's limits.
    pub fn current_for(&self, action: f64) -> f64 {
        let (lo, hi) = (self.info.min_current_a, self.info.max_current_a);
        (lo + (action.clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo)).clamp(lo, hi)
    }

    /// One lock-step step.
    pub async fn step(&mut self, charge_current_a: Vec<f64>) -> Result<pb::StepResponse> {
        self.send(charge_current_a).await?;
        self.receive().await
    }

    /// Sends a step's currents without waiting for its answer (see [`PackEnv::receive`]),
    /// so that packs on several servers step at once.
    pub async fn send(&mut self, charge_current_a: Vec<f64>) -> Result<()> {
        self.requests
            .send(pb::StepRequest {
                pack_id: self.info.pack_id.clone(),
                charge_current_a,
            })
            .await
            .map_err(|_| PlantLost("the step stream closed".into()).into())
    }

    /// The answer to the step sent last.
    pub async fn receive(&mut self) -> Result<pb::StepResponse> {
        match self.responses.message().await {
            Ok(Some(r)) => Ok(r),
            Ok(None) => Err(PlantLost("the server ended the step stream".into()).into()),
            Err(s) => Err(call_error("Step", s, true)),
        }
    }

    /// Resets every cell to the pack's initial conditions.
    pub async fn reset_all(&mut self) -> Result<pb::ResetCellsResponse> {
        let r = self
            .client
            .reset_cells(pb::ResetCellsRequest {
                pack_id: self.info.pack_id.clone(),
                cells: vec![],
                initial: None,
                age: pb::AgeOnReset::Unspecified as i32,
            })
            .await
            .map_err(|s| call_error("ResetCells", s, true))?;
        Ok(r.into_inner())
    }

    /// Deletes the pack.
    pub async fn close(mut self) -> Result<()> {
        drop(self.requests);
        self.client
            .delete_pack(pb::DeletePackRequest {
                pack_id: self.info.pack_id.clone(),
            })
            .await
            .map_err(|s| anyhow::anyhow!("DeletePack: {}", s.message()))?;
        Ok(())
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gone_server_is_lost_and_a_refusal_is_not() {
        use tonic::{Code, Status};
        for code in [Code::Unavailable, Code::Unknown, Code::Cancelled] {
            assert!(is_plant_lost(&call_error(
                "Step",
                Status::new(code, "x"),
                false
            )));
        }
        let unknown_pack = || Status::not_found("unknown pack");
        assert!(is_plant_lost(&call_error("Step", unknown_pack(), true)));
        assert!(!is_plant_lost(&call_error(
            "CreatePack",
            unknown_pack(),
            false
        )));
        let refused = call_error("Step", Status::invalid_argument("current is NaN"), true);
        assert!(!is_plant_lost(&refused));
        assert_eq!(
            refused.to_string(),
            "Step: current is NaN (InvalidArgument)"
        );
        // Context on top keeps the kind.
        let lost: anyhow::Error = PlantLost("the step stream closed".into()).into();
        assert!(is_plant_lost(&lost.context("evaluating")));
    }

    #[test]
    fn the_capacity_comes_last_after_the_ambient_scaled_by_the_1c_charge() {
        let observer = Observer {
            capacity_ah: Some(60.0),
            ..Observer::new(ObsMode::Reduced, true)
        };
        assert_eq!((observer.dim(), observer.raw_dim()), (4, 4));
        let mut out = Vec::new();
        observer.normalise(
            &[0.3, 286.0, 330.0, 57.0, 0.5, 308.0, 264.0, 60.0],
            &mut out,
        );
        let expected = [-0.2f32, -1.0, 1.0, -0.5, 0.0, 0.0, -2.0, 0.0];
        for (got, want) in out.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{out:?}");
        }
        let on_strings = Observer {
            strings: true,
            ..observer
        };
        assert_eq!(
            on_strings.raw_dim(),
            battery_plant::string::BMS_VIEW_SIZE + 2
        );
    }

    #[test]
    fn normalisation_matches_the_authors_scaling() {
        let mut out = Vec::new();
        Observer::new(ObsMode::Outputs, false).normalise(&[0.8, 4.1, 330.0], &mut out);
        assert_eq!(out, vec![0.3f32, 0.5, 1.0]);
        out.clear();
        Observer::new(ObsMode::Reduced, false).normalise(&[0.3, 286.0, 0.5, 308.0], &mut out);
        assert_eq!(out, vec![-0.2f32, -1.0, 0.0, 0.0]);
        out.clear();
        // The ambient comes last and is scaled like the cell temperature.
        let with_ambient = Observer::new(ObsMode::Reduced, true);
        assert_eq!(with_ambient.dim(), 3);
        with_ambient.normalise(&[0.3, 286.0, 330.0, 0.5, 308.0, 286.0], &mut out);
        assert_eq!(out, vec![-0.2f32, -1.0, 1.0, 0.0, 0.0, -1.0]);
        // A string's BMS view [min_soc, mean_soc, max_v, max_t]: the worst cells, scaled alike.
        let view = [0.3, 0.4, 4.1, 330.0];
        for (mode, expected) in [
            (ObsMode::Reduced, vec![-0.2f32, 1.0]),
            (ObsMode::Outputs, vec![-0.2f32, -0.1, 0.5, 1.0]),
        ] {
            let on_string = Observer {
                strings: true,
                ..Observer::new(mode, false)
            };
            out.clear();
            on_string.normalise(&view, &mut out);
            assert_eq!((on_string.dim(), on_string.raw_dim()), (expected.len(), 4));
            assert!(
                out.iter().zip(&expected).all(|(a, b)| (a - b).abs() < 1e-6),
                "{out:?}"
            );
        }
    }

    #[test]
    fn the_full_layout_follows_the_models_grid() {
        use battery_model::{Grid, Model, ParameterSet};
        let default = Observer::new(ObsMode::Full, false);
        assert_eq!(default.dim(), 61);
        let grid = Grid {
            particle_n: 10,
            particle_p: 14,
            electrolyte: [6, 4, 6],
        };
        let model = Model::new(ParameterSet::builtin("nmc-pouch").unwrap(), grid).unwrap();
        let l = FullLayout::of(&model);
        assert_eq!(
            (l.anode_nodes, l.cathode_nodes, l.electrolyte_nodes),
            (9, 13, 13)
        );
        assert_eq!(l.len(), model.state_len());
        // A relaxed cell: uniform particles at their stoichiometries, salt at its initial value.
        let mut raw = vec![0.0; l.len()];
        let (theta_n, theta_p) = (0.3, 0.7);
        raw[..9].fill(theta_n * l.anode_max_mol_m3);
        raw[9..22].fill(theta_p * l.cathode_max_mol_m3);
        raw[22..35].fill(l.electrolyte_initial_mol_m3);
        raw[35] = 330.0;
        let mut out = Vec::new();
        Observer {
            mode: ObsMode::Full,
            layout: l,
            ambient: false,
            strings: false,
            capacity_ah: None,
        }
        .normalise(&raw, &mut out);
        assert_eq!(out.len(), 36);
        assert!(out[..9].iter().all(|x| (x + 0.2).abs() < 1e-6));
        assert!(out[9..22].iter().all(|x| (x - 0.2).abs() < 1e-6));
        assert!(out[22..35].iter().all(|x| x.abs() < 1e-6));
        assert_eq!(out[35], 1.0);
    }
}

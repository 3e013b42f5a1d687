//! A pack on the plant server as a vectorised environment, stepped in lock-step over the
//! `StepStream` stream; observation normalisation and action scaling live here.

use anyhow::{bail, Context, Result};
use battery_proto::v1 as pb;
use pb::plant_service_client::PlantServiceClient;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;

/// Which observation the agent learns from (the server's observation modes).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum ObsMode {
    /// SOC and temperature (the paper's simplified state).
    Reduced,
    /// SOC, voltage and temperature.
    Outputs,
    /// All 61 model states (the paper's full state).
    Full,
}

impl ObsMode {
    /// Length of one observation vector (the full state on the default grid).
    pub fn dim(self) -> usize {
        match self {
            Self::Reduced => 2,
            Self::Outputs => 3,
            Self::Full => FULL_STATE,
        }
    }

    /// The protocol's value.
    pub fn proto(self) -> pb::ObservationMode {
        match self {
            Self::Reduced => pb::ObservationMode::Reduced,
            Self::Outputs => pb::ObservationMode::Outputs,
            Self::Full => pb::ObservationMode::Full,
        }
    }
}

/// Scaling of observations into roughly [-1, 1], as the authors' code does for
/// [SOC, V, T]: `SOC - 0.5`, `(V - 3.5) / 1.2`, `(T - 308) / 22`. Full states use the
/// nmc-pouch maxima: solid concentrations `c / c_max - 0.5` (anode 30542, cathode 49521
/// mol/m^3), electrolyte `c / 1000 - 1`, temperature as above.
pub fn normalise(mode: ObsMode, raw: &[f64], out: &mut Vec<f32>) {
    let t = |k: f64| ((k - 308.0) / 22.0) as f32;
    match mode {
        ObsMode::Reduced => {
            for o in raw.chunks_exact(2) {
                out.extend_from_slice(&[(o[0] - 0.5) as f32, t(o[1])]);
            }
        }
        ObsMode::Outputs => {
            for o in raw.chunks_exact(3) {
                out.extend_from_slice(&[(o[0] - 0.5) as f32, ((o[1] - 3.5) / 1.2) as f32, t(o[2])]);
            }
        }
        ObsMode::Full => {
            for o in raw.chunks_exact(FULL_STATE) {
                out.extend(o[..19].iter().map(|c| (c / 30542.0 - 0.5) as f32));
                out.extend(o[19..38].iter().map(|c| (c / 49521.0 - 0.5) as f32));
                out.extend(o[38..60].iter().map(|c| (c / 1000.0 - 1.0) as f32));
                out.push(t(o[60]));
            }
        }
    }
}

/// Length of a full observation on the default grid (19 + 19 + 22 + 1).
pub const FULL_STATE: usize = 61;

/// A pack being stepped over one stream.
pub struct PackEnv {
    client: PlantServiceClient<Channel>,
    requests: mpsc::Sender<pb::StepRequest>,
    responses: tonic::Streaming<pb::StepResponse>,
    /// The pack's effective settings.
    pub info: pb::PackInfo,
}

/// Connects to the plant server.
pub async fn connect(endpoint: &str) -> Result<PlantServiceClient<Channel>> {
    let channel = Channel::from_shared(endpoint.to_string())
        .context("bad --endpoint")?
        .tcp_nodelay(true)
        .initial_stream_window_size(16 << 20)
        .initial_connection_window_size(16 << 20)
        .connect()
        .await
        .with_context(|| format!("cannot reach the plant server at {endpoint}"))?;
    Ok(PlantServiceClient::new(channel).max_decoding_message_size(256 << 20))
}

impl PackEnv {
    /// Creates a pack and opens its stream; returns the environment and first observations.
    pub async fn create(
        mut client: PlantServiceClient<Channel>,
        req: pb::CreatePackRequest,
    ) -> Result<(Self, Vec<f64>)> {
        let created = client
            .create_pack(req)
            .await
            .map_err(|s| anyhow::anyhow!("CreatePack: {}", s.message()))?
            .into_inner();
        let info = created.info.context("CreatePack returned no info")?;
        if info.observation == pb::ObservationMode::Full as i32
            && info.observation_size as usize != FULL_STATE
        {
            bail!("full observations of {} values: the agent's normalisation expects the 61-state grid", info.observation_size);
        }
        let (requests, rx) = mpsc::channel(1);
        let responses = client
            .step_stream(ReceiverStream::new(rx))
            .await
            .map_err(|s| anyhow::anyhow!("StepStream: {}", s.message()))?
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

    /// Number of cells.
    pub fn num_cells(&self) -> usize {
        self.info.num_cells as usize
    }

    /// Charging current for an action in [-1, 1]: the tanh range mapped onto the pack's limits.
    pub fn current_for(&self, action: f64) -> f64 {
        let (lo, hi) = (self.info.min_current_a, self.info.max_current_a);
        (lo + (action.clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo)).clamp(lo, hi)
    }

    /// One lock-step step.
    pub async fn step(&mut self, charge_current_a: Vec<f64>) -> Result<pb::StepResponse> {
        self.requests
            .send(pb::StepRequest {
                pack_id: self.info.pack_id.clone(),
                charge_current_a,
            })
            .await
            .context("the step stream closed")?;
        match self.responses.message().await {
            Ok(Some(r)) => Ok(r),
            Ok(None) => bail!("the server ended the step stream"),
            Err(s) => bail!("Step: {} ({:?})", s.message(), s.code()),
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
            })
            .await
            .map_err(|s| anyhow::anyhow!("ResetCells: {}", s.message()))?;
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

/// Initial conditions drawn as in the authors' training: OCV ~ U(3.5, 3.7) V, T0 ~ U(298, 305) K.
pub fn authors_random_initial() -> pb::InitialConditions {
    pb::InitialConditions {
        kind: Some(pb::initial_conditions::Kind::Random(pb::RandomInitial {
            start: Some(pb::random_initial::Start::OcvV(pb::Range {
                min: 3.5,
                max: 3.7,
            })),
            temp_k: Some(pb::Range {
                min: 298.0,
                max: 305.0,
            }),
        })),
    }
}

/// Fixed initial conditions, one `(ocv_v, temp_k)` per cell.
pub fn fixed_initial(cells: &[(f64, f64)]) -> pb::InitialConditions {
    pb::InitialConditions {
        kind: Some(pb::initial_conditions::Kind::Fixed(pb::FixedInitial {
            cells: cells
                .iter()
                .map(|&(v, t)| pb::CellInitial {
                    start: Some(pb::cell_initial::Start::OcvV(v)),
                    temp_k: Some(t),
                })
                .collect(),
        })),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_matches_the_authors_scaling() {
        let mut out = Vec::new();
        normalise(ObsMode::Outputs, &[0.8, 4.1, 330.0], &mut out);
        assert_eq!(out, vec![0.3f32, 0.5, 1.0]);
        out.clear();
        normalise(ObsMode::Reduced, &[0.3, 286.0, 0.5, 308.0], &mut out);
        assert_eq!(out, vec![-0.2f32, -1.0, 0.0, 0.0]);
    }
}

//! The plant as the training loop sees it: the training units split contiguously across
//! one or more servers (one pack and one stream per server, stepped at once, their answers
//! joined in unit order) and the evaluation packs on the first server; every pack created
//! again on new connections when a server goes away (bounded exponential backoff, each
//! attempt logged on stderr); and the training packs' history since they were created, from
//! which a checkpoint restores them exactly.

use crate::ddpg::learner::Learner;
use crate::env::{self, is_plant_lost, Observer, PackEnv, PlantLost, Server};
use crate::train::{evaluate_packs, Evaluation};
use anyhow::{bail, Context, Result};
use battery_proto::v1 as pb;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::time::{Duration, Instant};

/// How long and how often to try reaching a plant server that went away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetryPolicy {
    /// Wait before the first attempt, s; each further wait doubles.
    pub first_delay_s: f64,
    /// Longest wait between attempts, s.
    pub max_delay_s: f64,
    /// Give up when the next attempt would start later than this after the loss, s.
    pub budget_s: f64,
}

impl RetryPolicy {
    /// Checks that the waits are finite, positive and ordered.
    pub fn validate(&self) -> Result<()> {
        let (first, max, budget) = (self.first_delay_s, self.max_delay_s, self.budget_s);
        anyhow::ensure!(
            first.is_finite() && max.is_finite() && budget.is_finite(),
            "reconnection delays and budget must be finite"
        );
        anyhow::ensure!(
            0.0 < first && first <= max && budget >= 0.0,
            "reconnection delays must satisfy 0 < first <= max and the budget be >= 0 s, \
             got {first}, {max}, {budget}"
        );
        Ok(())
    }
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self {
            first_delay_s: 0.25,
            max_delay_s: 8.0,
            budget_s: 60.0,
        }
    }
}

/// What made the training packs what they are: the seed they were created with and every
/// current sent to them since, a step's currents end to end (every unit of every server, in
/// order). The server is deterministic, so packs created from the same requests and stepped
/// with the same currents are the same packs, bit for bit.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PackHistory {
    /// The packs' seed.
    pub seed: u64,
    /// Charging currents sent, A, one per unit per step.
    pub currents_a: Vec<f64>,
}

/// The outcome of a training step.
#[derive(Debug)]
pub enum Stepped {
    /// The packs stepped: their answers joined as one pack over all units would give them.
    Step(Box<pb::StepResponse>),
    /// A server was lost and every training pack created again: every open episode was cut
    /// short; these are the new packs' first observations.
    Restarted(Vec<f64>),
}

/// How long a pack being replaced may take to be deleted, s: a server that is gone is not
/// waited for (its packs went with it, or its idle timeout deletes them).
const CLOSE_TIMEOUT_S: f64 = 2.0;

/// The servers and what to create on them.
struct Layout {
    servers: Vec<Server>,
    train_request: pb::CreatePackRequest,
    eval_requests: Vec<pb::CreatePackRequest>,
    /// The units of each server's training pack, contiguous and in server order.
    shares: Vec<Range<usize>>,
}

impl Layout {
    /// Splits `train_request`'s units across `servers`; several servers need per-cell
    /// random streams (`first_cell_index`), so that the split does not change the draws.
    fn new(
        servers: &[Server],
        train_request: pb::CreatePackRequest,
        eval_requests: Vec<pb::CreatePackRequest>,
    ) -> Result<Self> {
        anyhow::ensure!(!servers.is_empty(), "no plant server given");
        let units = (train_request.num_cells / cells_per_unit(&train_request)) as usize;
        if servers.len() > 1 {
            anyhow::ensure!(
                train_request.first_cell_index.is_some(),
                "several plant servers need per-cell random streams (first_cell_index), so \
                 that splitting the cells does not change what they draw"
            );
            anyhow::ensure!(
                servers.len() <= units,
                "{} plant servers for {units} training units: each needs at least one",
                servers.len()
            );
        }
        Ok(Self {
            servers: servers.to_vec(),
            train_request,
            eval_requests,
            shares: shares(units, servers.len()),
        })
    }

    /// Units in all.
    fn units(&self) -> usize {
        self.shares.last().map_or(0, |s| s.end)
    }

    /// The request of server `k`'s training pack, created with `seed`.
    fn train_request(&self, k: usize, seed: u64) -> pb::CreatePackRequest {
        let (units, s) = (&self.shares[k], cells_per_unit(&self.train_request));
        pb::CreatePackRequest {
            num_cells: units.len() as u32 * s,
            first_cell_index: self
                .train_request
                .first_cell_index
                .map(|first| first + units.start as u32 * s),
            seed,
            ..self.train_request.clone()
        }
    }

    /// Connects to every server and creates the training packs with `seed` and the
    /// evaluation packs on the first server; returns them and the training packs' first
    /// observations, joined. On failure deletes the packs it made.
    async fn create(&self, seed: u64) -> Result<(Vec<PackEnv>, Vec<PackEnv>, Vec<f64>)> {
        let (mut train, mut evals, mut raw) = (Vec::new(), Vec::new(), Vec::new());
        for (k, server) in self.servers.iter().enumerate() {
            let made = async {
                let client = env::connect(server)
                    .await
                    .map_err(|e| PlantLost(format!("{e:#}")))?;
                let (pack, first) =
                    PackEnv::create(client.clone(), self.train_request(k, seed)).await?;
                train.push(pack);
                raw.extend(first);
                if k == 0 {
                    for request in &self.eval_requests {
                        evals.push(PackEnv::create(client.clone(), request.clone()).await?.0);
                    }
                }
                anyhow::Ok(())
            }
            .await;
            if let Err(e) = made {
                close_all(train.into_iter().chain(evals)).await;
                return Err(e.context(format!("the plant server at {}", server.endpoint)));
            }
        }
        anyhow::ensure!(!evals.is_empty(), "no evaluation pack");
        Ok((train, evals, raw))
    }

    /// Sends each training pack its share of `charge_current_a`, then collects the answers
    /// (so that the servers step at once) and joins them.
    async fn step(
        &self,
        train: &mut [PackEnv],
        charge_current_a: &[f64],
    ) -> Result<pb::StepResponse> {
        for (k, pack) in train.iter_mut().enumerate() {
            pack.send(charge_current_a[self.shares[k].clone()].to_vec())
                .await
                .with_context(|| format!("the plant server at {}", self.servers[k].endpoint))?;
        }
        let mut answers = Vec::with_capacity(train.len());
        for (k, pack) in train.iter_mut().enumerate() {
            answers.push(
                pack.receive()
                    .await
                    .with_context(|| format!("the plant server at {}", self.servers[k].endpoint))?,
            );
        }
        Ok(join(answers))
    }
}

/// Cells per unit of a pack request: the string length, or 1.
fn cells_per_unit(request: &pb::CreatePackRequest) -> u32 {
    request
        .topology
        .as_ref()
        .map_or(1, |t| t.cells_per_string.max(1))
}

/// `units` split into `parts` contiguous ranges in order, as even as possible (the first
/// ones one longer when it does not divide).
fn shares(units: usize, parts: usize) -> Vec<Range<usize>> {
    let (each, longer) = (units / parts, units % parts);
    let mut start = 0;
    (0..parts)
        .map(|k| {
            let len = each + usize::from(k < longer);
            start += len;
            start - len..start
        })
        .collect()
}

/// Deletes packs, each given at most [`CLOSE_TIMEOUT_S`]; failures are ignored (the pack is
/// gone with its server, or its idle timeout deletes it).
async fn close_all(packs: impl IntoIterator<Item = PackEnv>) {
    for pack in packs {
        let _ = tokio::time::timeout(Duration::from_secs_f64(CLOSE_TIMEOUT_S), pack.close()).await;
    }
}

/// The answers of packs stepped together, as one pack over all their units gives it: every
/// per-unit and per-cell field joined in order, reset units and faulted cells numbered
/// across the packs. The step count is the first pack's (they step together); the timing is
/// dropped (each server timed its own part).
fn join(answers: Vec<pb::StepResponse>) -> pb::StepResponse {
    let mut answers = answers.into_iter();
    let mut whole = answers.next().unwrap_or_default();
    if answers.len() == 0 {
        return whole;
    }
    whole.timing = None;
    let mut units = whole.rewards.len() as u32;
    let mut cells = whole.measurements.as_ref().map_or(0, |m| m.soc.len()) as u32;
    for part in answers {
        // Named field by field, so that a field added to the protocol cannot be dropped here.
        let pb::StepResponse {
            pack_id: _,
            step: _,
            observation_size: _,
            observations,
            rewards,
            terminated,
            truncated,
            status,
            faults,
            measurements,
            reset_cells,
            final_observations,
            timing: _,
        } = part;
        let part_units = rewards.len() as u32;
        let part_cells = measurements.as_ref().map_or(0, |m| m.soc.len()) as u32;
        whole.observations.extend(observations);
        whole.rewards.extend(rewards);
        whole.terminated.extend(terminated);
        whole.truncated.extend(truncated);
        whole.status.extend(status);
        whole
            .faults
            .extend(faults.into_iter().map(|f| pb::CellFault {
                cell: f.cell + cells,
                ..f
            }));
        if let (Some(m), Some(more)) = (whole.measurements.as_mut(), measurements) {
            join_measurements(m, more);
        }
        whole
            .reset_cells
            .extend(reset_cells.iter().map(|u| u + units));
        whole.final_observations.extend(final_observations);
        (units, cells) = (units + part_units, cells + part_cells);
    }
    whole
}

/// Appends `more`'s entries to `m`'s, field by field.
fn join_measurements(m: &mut pb::Measurements, more: pb::Measurements) {
    let pb::Measurements {
        voltage_v,
        temp_k,
        soc,
        current_a,
        plating_overpotential_v,
        voltage_violation_v,
        temp_violation_k,
        episode_time_s,
        episode_steps,
        plating_violation_v,
        ambient_temp_k,
        string_voltage_v,
    } = more;
    m.voltage_v.extend(voltage_v);
    m.temp_k.extend(temp_k);
    m.soc.extend(soc);
    m.current_a.extend(current_a);
    m.plating_overpotential_v.extend(plating_overpotential_v);
    m.voltage_violation_v.extend(voltage_violation_v);
    m.temp_violation_k.extend(temp_violation_k);
    m.episode_time_s.extend(episode_time_s);
    m.episode_steps.extend(episode_steps);
    m.plating_violation_v.extend(plating_violation_v);
    m.ambient_temp_k.extend(ambient_temp_k);
    m.string_voltage_v.extend(string_voltage_v);
}

/// The training and evaluation packs, kept alive across server restarts.
pub struct Plant {
    layout: Layout,
    retry: RetryPolicy,
    train: Vec<PackEnv>,
    evals: Vec<PackEnv>,
    history: PackHistory,
    /// First observations of training packs created again during an evaluation, for the
    /// next step to hand over.
    replaced: Option<Vec<f64>>,
    /// Times a server was lost and the packs created again.
    restarts: u64,
}

impl Plant {
    /// Connects to `servers`, creates the training packs (the units of `train_request`
    /// split across the servers) as `history` records them (its seed replaces the
    /// request's; its currents are stepped again) and the evaluation packs on the first
    /// server; returns the plant and the training packs' current observations, joined.
    /// `restarts` counts the losses before (it seeds the packs created after the next one).
    pub async fn open(
        servers: &[Server],
        retry: RetryPolicy,
        train_request: pb::CreatePackRequest,
        eval_requests: Vec<pb::CreatePackRequest>,
        history: PackHistory,
        restarts: u64,
    ) -> Result<(Self, Vec<f64>)> {
        let layout = Layout::new(servers, train_request, eval_requests)?;
        let (mut train, evals, mut raw) = layout.create(history.seed).await?;
        for currents in history.currents_a.chunks(layout.units()) {
            raw = layout.step(&mut train, currents).await?.observations;
        }
        let plant = Self {
            layout,
            retry,
            train,
            evals,
            history,
            replaced: None,
            restarts,
        };
        Ok((plant, raw))
    }

    /// Number of units the policy drives, one current each, over every server.
    pub fn num_units(&self) -> usize {
        self.layout.units()
    }

    /// Cells per unit: the string length, or 1.
    pub fn cells_per_unit(&self) -> usize {
        self.train[0].cells_per_unit()
    }

    /// Charging current for an action in [-1, 1] (every training pack has the same limits).
    pub fn current_for(&self, action: f64) -> f64 {
        self.train[0].current_for(action)
    }

    /// The training packs' history since they were created.
    pub fn history(&self) -> &PackHistory {
        &self.history
    }

    /// Times a server was lost.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Whether training packs created again have not been handed over by [`Plant::step`]
    /// yet (the loop's observations are then the lost packs').
    pub fn restart_pending(&self) -> bool {
        self.replaced.is_some()
    }

    /// Steps the training packs, one current per unit; if a server is lost, waits for it
    /// and creates every pack again.
    pub async fn step(&mut self, charge_current_a: Vec<f64>) -> Result<Stepped> {
        if let Some(raw) = self.replaced.take() {
            return Ok(Stepped::Restarted(raw));
        }
        self.history.currents_a.extend_from_slice(&charge_current_a);
        match self.layout.step(&mut self.train, &charge_current_a).await {
            Ok(r) => Ok(Stepped::Step(Box::new(r))),
            Err(e) if is_plant_lost(&e) => Ok(Stepped::Restarted(self.recover(&e).await?)),
            Err(e) => Err(e),
        }
    }

    /// Evaluates `learner` on the evaluation packs (see [`evaluate_packs`]); if their server
    /// is lost, waits for it, creates the packs again and evaluates from the start.
    pub async fn evaluate(&mut self, learner: &Learner, observer: &Observer) -> Result<Evaluation> {
        loop {
            match evaluate_packs(learner, &mut self.evals, observer).await {
                Ok(ev) => return Ok(ev),
                Err(e) if is_plant_lost(&e) => {
                    let e = e.context(format!(
                        "the plant server at {}",
                        self.layout.servers[0].endpoint
                    ));
                    self.replaced = Some(self.recover(&e).await?);
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Deletes every pack.
    pub async fn close(self) -> Result<()> {
        for pack in self.train.into_iter().chain(self.evals) {
            pack.close().await?;
        }
        Ok(())
    }

    /// After `lost`: tries to connect and create every pack until it works or the retry
    /// budget is spent, then deletes the packs it replaces; returns the new training packs'
    /// first observations. Every pack is created again, not only the lost server's, so that
    /// the packs stay what one seed and the currents since make them (see [`PackHistory`]).
    async fn recover(&mut self, lost: &anyhow::Error) -> Result<Vec<f64>> {
        self.restarts += 1;
        let seed = self
            .layout
            .train_request
            .seed
            .wrapping_add(self.restarts.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        eprintln!("ddpg-agent: lost {lost:#}; reconnecting");
        let started = Instant::now();
        let (mut delay_s, mut attempt) = (self.retry.first_delay_s, 0);
        while started.elapsed().as_secs_f64() + delay_s <= self.retry.budget_s {
            tokio::time::sleep(Duration::from_secs_f64(delay_s)).await;
            attempt += 1;
            match self.layout.create(seed).await {
                Ok((train, evals, raw)) => {
                    eprintln!(
                        "ddpg-agent: attempt {attempt}: reconnected after {:.1} s; packs created again",
                        started.elapsed().as_secs_f64()
                    );
                    let old = std::mem::replace(&mut self.train, train);
                    let old_evals = std::mem::replace(&mut self.evals, evals);
                    close_all(old.into_iter().chain(old_evals)).await;
                    self.history = PackHistory {
                        seed,
                        currents_a: Vec::new(),
                    };
                    return Ok(raw);
                }
                Err(e) if is_plant_lost(&e) => {
                    eprintln!("ddpg-agent: attempt {attempt} failed: {e:#}");
                }
                Err(e) => return Err(e),
            }
            delay_s = (delay_s * 2.0).min(self.retry.max_delay_s);
        }
        let endpoints: Vec<&str> = self
            .layout
            .servers
            .iter()
            .map(|s| s.endpoint.as_str())
            .collect();
        let (servers, back) = match endpoints.len() {
            1 => ("server", "did not come back"),
            _ => ("servers", "were not all back"),
        };
        bail!(
            "the plant {servers} at {} {back} within {} s ({attempt} attempts)",
            endpoints.join(", "),
            self.retry.budget_s
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_split_contiguously_and_as_evenly_as_possible() {
        assert_eq!(shares(16, 1), vec![0..16]);
        assert_eq!(shares(16, 2), vec![0..8, 8..16]);
        assert_eq!(shares(7, 3), vec![0..3, 3..5, 5..7]);
        assert_eq!(shares(2, 2), vec![0..1, 1..2]);
    }

    fn servers(n: usize) -> Vec<Server> {
        (0..n)
            .map(|k| Server {
                endpoint: format!("http://127.0.0.1:{}", 50051 + k),
                credentials: Default::default(),
            })
            .collect()
    }

    #[test]
    fn each_server_gets_its_cells_and_their_global_index() {
        let strings = pb::CreatePackRequest {
            num_cells: 15, // 5 strings of 3
            topology: Some(pb::Topology {
                cells_per_string: 3,
                ..Default::default()
            }),
            first_cell_index: Some(0),
            seed: 9,
            ..Default::default()
        };
        let layout = Layout::new(&servers(2), strings.clone(), Default::default()).unwrap();
        assert_eq!(layout.units(), 5);
        let (a, b) = (layout.train_request(0, 4), layout.train_request(1, 4));
        assert_eq!((a.num_cells, a.first_cell_index, a.seed), (9, Some(0), 4));
        assert_eq!((b.num_cells, b.first_cell_index, b.seed), (6, Some(9), 4));
        assert_eq!(b.topology, strings.topology);
        let single_stream = pb::CreatePackRequest {
            first_cell_index: None,
            ..strings.clone()
        };
        let refused = Layout::new(&servers(2), single_stream.clone(), Default::default());
        assert!(refused
            .err()
            .unwrap()
            .to_string()
            .contains("per-cell random streams"));
        assert!(Layout::new(&servers(1), single_stream, Default::default()).is_ok());
        let refused = Layout::new(&servers(6), strings, Default::default());
        assert!(refused
            .err()
            .unwrap()
            .to_string()
            .contains("6 plant servers for 5 training units"));
    }

    /// An answer of `units` one-cell units whose values start at `base`.
    fn answer(units: u32, base: f64, reset: Vec<u32>, faulted: Vec<u32>) -> pb::StepResponse {
        let values = |k: u32| (0..units).map(|i| base + (k * 100 + i) as f64).collect();
        pb::StepResponse {
            pack_id: format!("pack-{base}"),
            step: 3,
            observation_size: 1,
            observations: values(0),
            rewards: values(1),
            terminated: (0..units).map(|i| reset.contains(&i)).collect(),
            truncated: vec![false; units as usize],
            status: vec![pb::CellStatus::Ok as i32; units as usize],
            faults: faulted
                .iter()
                .map(|&cell| pb::CellFault {
                    cell,
                    reason: format!("cell {cell}"),
                })
                .collect(),
            measurements: Some(pb::Measurements {
                soc: values(2),
                episode_steps: (0..units).collect(),
                ..Default::default()
            }),
            final_observations: reset.iter().map(|&i| base + 1000.0 + i as f64).collect(),
            reset_cells: reset,
            timing: Some(Default::default()),
        }
    }

    #[test]
    fn joined_answers_are_one_packs_answer() {
        let a = answer(2, 0.0, vec![1], vec![0]);
        assert_eq!(join(vec![a.clone()]), a, "one answer passes through");
        let b = answer(3, 10.0, vec![0, 2], vec![2]);
        let whole = join(vec![a.clone(), b.clone()]);
        assert_eq!(
            whole.observations,
            [&a.observations[..], &b.observations].concat()
        );
        assert_eq!(whole.rewards, [&a.rewards[..], &b.rewards].concat());
        assert_eq!(whole.terminated, vec![false, true, true, false, true]);
        assert_eq!(whole.status.len(), 5);
        assert_eq!(
            whole.reset_cells,
            vec![1, 2, 4],
            "numbered across the packs"
        );
        assert_eq!(whole.final_observations, vec![1001.0, 1010.0, 1012.0]);
        let faulted: Vec<u32> = whole.faults.iter().map(|f| f.cell).collect();
        assert_eq!(faulted, vec![0, 4]);
        assert_eq!(whole.faults[1].reason, "cell 2");
        let m = whole.measurements.unwrap();
        assert_eq!(m.soc, vec![200.0, 201.0, 210.0, 211.0, 212.0]);
        assert_eq!(m.episode_steps, vec![0, 1, 0, 1, 2]);
        assert_eq!((whole.step, whole.timing), (3, None));
    }
}

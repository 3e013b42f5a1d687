//! The training units split contiguously across one or more servers (one pack and one
//! stream per server, stepped at once, their answers joined in unit order), and the
//! evaluation packs on the first server.

use crate::plant::env::{self, PackEnv, PlantLost, Server};
use anyhow::{Context, Result};
use battery_proto::v1 as pb;
use std::ops::Range;
use std::time::Duration;

/// How long a pack being replaced may take to be deleted, s: a server that is gone is not
/// waited for (its packs went with it, or its idle timeout deletes them).
const CLOSE_TIMEOUT_S: f64 = 2.0;

/// The servers and what to create on them.
pub(super) struct Layout {
    /// The plant servers, the first also running the evaluation packs.
    pub(super) servers: Vec<Server>,
    /// The training pack of every unit, before it is split.
    pub(super) train_request: pb::CreatePackRequest,
    eval_requests: Vec<pb::CreatePackRequest>,
    /// The units of each server's training pack, contiguous and in server order.
    shares: Vec<Range<usize>>,
}

impl Layout {
    /// Splits `train_request`'s units across `servers`; several servers need per-cell
    /// random streams (`first_cell_index`), so that the split does not change the draws.
    pub(super) fn new(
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
    pub(super) fn units(&self) -> usize {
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
    pub(super) async fn create(&self, seed: u64) -> Result<(Vec<PackEnv>, Vec<PackEnv>, Vec<f64>)> {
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
    pub(super) async fn step(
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
pub(super) async fn close_all(packs: impl IntoIterator<Item = PackEnv>) {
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
        charge_time_s,
        episode_steps,
        plating_violation_v,
        ambient_temp_k,
        string_voltage_v,
        capacity_ah,
        lithium_lost_step_ah,
        lithium_lost_ah,
        sei_lithium_ah,
        plated_lithium_ah,
        dead_lithium_ah,
        film_resistance_ohm_m2,
    } = more;
    m.voltage_v.extend(voltage_v);
    m.temp_k.extend(temp_k);
    m.soc.extend(soc);
    m.current_a.extend(current_a);
    m.plating_overpotential_v.extend(plating_overpotential_v);
    m.voltage_violation_v.extend(voltage_violation_v);
    m.temp_violation_k.extend(temp_violation_k);
    m.episode_time_s.extend(episode_time_s);
    m.charge_time_s.extend(charge_time_s);
    m.episode_steps.extend(episode_steps);
    m.plating_violation_v.extend(plating_violation_v);
    m.ambient_temp_k.extend(ambient_temp_k);
    m.string_voltage_v.extend(string_voltage_v);
    m.capacity_ah.extend(capacity_ah);
    m.lithium_lost_step_ah.extend(lithium_lost_step_ah);
    m.lithium_lost_ah.extend(lithium_lost_ah);
    m.sei_lithium_ah.extend(sei_lithium_ah);
    m.plated_lithium_ah.extend(plated_lithium_ah);
    m.dead_lithium_ah.extend(dead_lithium_ah);
    m.film_resistance_ohm_m2.extend(film_resistance_ohm_m2);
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

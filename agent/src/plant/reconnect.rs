//! The plant as the training loop sees it: the training packs over one or more servers and
//! the evaluation packs (see `layout.rs`); every pack created again on new connections when
//! a server goes away (bounded exponential backoff, each attempt logged on stderr); and the
//! training packs' history since they were created, from which a checkpoint restores them
//! exactly.

use crate::plant::env::{is_plant_lost, PackEnv, Server};
use crate::plant::layout::{close_all, Layout};
use anyhow::{bail, Result};
use battery_proto::v1 as pb;
use serde::{Deserialize, Serialize};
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

    /// The evaluation packs, on the first server.
    pub fn evaluation_packs(&mut self) -> &mut [PackEnv] {
        &mut self.evals
    }

    /// After the evaluation packs' server was `lost`: waits for it and creates every pack
    /// again; the new training packs' first observations wait for the next [`Plant::step`].
    pub async fn recover_evaluations(&mut self, lost: anyhow::Error) -> Result<()> {
        let lost = lost.context(format!(
            "the plant server at {}",
            self.layout.servers[0].endpoint
        ));
        self.replaced = Some(self.recover(&lost).await?);
        Ok(())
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

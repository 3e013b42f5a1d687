//! The plant as the training loop sees it: a training pack and an evaluation pack on one
//! server, created again on a new connection when the server goes away (bounded
//! exponential backoff, each attempt logged on stderr), and the training pack's history
//! since it was created, from which a checkpoint restores it exactly.

use crate::ddpg::learner::Learner;
use crate::env::{self, is_plant_lost, Observer, PackEnv, PlantLost, Server};
use crate::train::{evaluate_packs, Evaluation};
use anyhow::{bail, Result};
use battery_proto::v1 as pb;
use battery_sim::transport::PlantChannel;
use pb::plant_service_client::PlantServiceClient;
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

/// What made the training pack what it is: the seed it was created with and every
/// current sent to it since, a step's currents end to end. The server is deterministic,
/// so a pack created from the same request and stepped with the same currents is the same
/// pack, bit for bit.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PackHistory {
    /// The pack's seed.
    pub seed: u64,
    /// Charging currents sent, A, one per unit per step.
    pub currents_a: Vec<f64>,
}

/// The outcome of a training step.
#[derive(Debug)]
pub enum Stepped {
    /// The pack stepped.
    Step(Box<pb::StepResponse>),
    /// The server was lost and the training pack created again: every open episode was cut
    /// short; these are the new pack's first observations.
    Restarted(Vec<f64>),
}

/// The training and evaluation packs, kept alive across server restarts.
pub struct Plant {
    server: Server,
    retry: RetryPolicy,
    train_request: pb::CreatePackRequest,
    eval_requests: Vec<pb::CreatePackRequest>,
    train: PackEnv,
    evals: Vec<PackEnv>,
    history: PackHistory,
    /// First observations of a training pack created again during an evaluation, for the
    /// next step to hand over.
    replaced: Option<Vec<f64>>,
    /// Times the server was lost and the packs created again.
    restarts: u64,
}

impl Plant {
    /// Connects to `server`, creates the training pack as `history` records it (its seed
    /// replaces the request's; its currents are stepped again) and the evaluation packs;
    /// returns the plant and the training pack's current observations. `restarts` counts
    /// the losses before (it seeds the packs created after the next one).
    pub async fn open(
        server: &Server,
        retry: RetryPolicy,
        train_request: pb::CreatePackRequest,
        eval_requests: Vec<pb::CreatePackRequest>,
        history: PackHistory,
        restarts: u64,
    ) -> Result<(Self, Vec<f64>)> {
        let client = env::connect(server).await?;
        let (mut train, mut raw) = PackEnv::create(
            client.clone(),
            pb::CreatePackRequest {
                seed: history.seed,
                ..train_request.clone()
            },
        )
        .await?;
        let units = train.num_units();
        for currents in history.currents_a.chunks(units) {
            raw = train.step(currents.to_vec()).await?.observations;
        }
        let evals = create_all(&client, &eval_requests).await?;
        let plant = Self {
            server: server.clone(),
            retry,
            train_request,
            eval_requests,
            train,
            evals,
            history,
            replaced: None,
            restarts,
        };
        Ok((plant, raw))
    }

    /// The training pack.
    pub fn train_pack(&self) -> &PackEnv {
        &self.train
    }

    /// The training pack's history since it was created.
    pub fn history(&self) -> &PackHistory {
        &self.history
    }

    /// Times the server was lost.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Whether a training pack created again has not been handed over by [`Plant::step`]
    /// yet (the loop's observations are then the lost pack's).
    pub fn restart_pending(&self) -> bool {
        self.replaced.is_some()
    }

    /// Steps the training pack; if the server is lost, waits for it and creates the packs
    /// again.
    pub async fn step(&mut self, charge_current_a: Vec<f64>) -> Result<Stepped> {
        if let Some(raw) = self.replaced.take() {
            return Ok(Stepped::Restarted(raw));
        }
        self.history.currents_a.extend_from_slice(&charge_current_a);
        match self.train.step(charge_current_a).await {
            Ok(r) => Ok(Stepped::Step(Box::new(r))),
            Err(e) if is_plant_lost(&e) => Ok(Stepped::Restarted(self.recover(&e).await?)),
            Err(e) => Err(e),
        }
    }

    /// Evaluates `learner` on the evaluation packs (see [`evaluate_packs`]); if the server
    /// is lost, waits for it, creates the packs again and evaluates from the start.
    pub async fn evaluate(&mut self, learner: &Learner, observer: &Observer) -> Result<Evaluation> {
        loop {
            match evaluate_packs(learner, &mut self.evals, observer).await {
                Ok(ev) => return Ok(ev),
                Err(e) if is_plant_lost(&e) => self.replaced = Some(self.recover(&e).await?),
                Err(e) => return Err(e),
            }
        }
    }

    /// Deletes every pack.
    pub async fn close(self) -> Result<()> {
        self.train.close().await?;
        for eval in self.evals {
            eval.close().await?;
        }
        Ok(())
    }

    /// After `lost`: tries to connect and create every pack until it works or the retry
    /// budget is spent; returns the new training pack's first observations.
    async fn recover(&mut self, lost: &anyhow::Error) -> Result<Vec<f64>> {
        self.restarts += 1;
        let seed = self
            .train_request
            .seed
            .wrapping_add(self.restarts.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        eprintln!(
            "ddpg-agent: lost the plant server at {} ({lost:#}); reconnecting",
            self.server.endpoint
        );
        let started = Instant::now();
        let (mut delay_s, mut attempt) = (self.retry.first_delay_s, 0);
        while started.elapsed().as_secs_f64() + delay_s <= self.retry.budget_s {
            tokio::time::sleep(Duration::from_secs_f64(delay_s)).await;
            attempt += 1;
            match self.create_packs(seed).await {
                Ok(raw) => {
                    eprintln!(
                        "ddpg-agent: attempt {attempt}: reconnected after {:.1} s; packs created again",
                        started.elapsed().as_secs_f64()
                    );
                    return Ok(raw);
                }
                Err(e) if is_plant_lost(&e) => {
                    eprintln!("ddpg-agent: attempt {attempt} failed: {e:#}");
                }
                Err(e) => return Err(e),
            }
            delay_s = (delay_s * 2.0).min(self.retry.max_delay_s);
        }
        bail!(
            "the plant server at {} did not come back within {} s ({attempt} attempts)",
            self.server.endpoint,
            self.retry.budget_s
        )
    }

    /// Connects anew and creates every pack, the training one with `seed`.
    async fn create_packs(&mut self, seed: u64) -> Result<Vec<f64>> {
        let client = env::connect(&self.server)
            .await
            .map_err(|e| PlantLost(format!("{e:#}")))?;
        let request = pb::CreatePackRequest {
            seed,
            ..self.train_request.clone()
        };
        let (train, raw) = PackEnv::create(client.clone(), request).await?;
        self.evals = create_all(&client, &self.eval_requests).await?;
        self.train = train;
        self.history = PackHistory {
            seed,
            currents_a: Vec::new(),
        };
        Ok(raw)
    }
}

/// Creates one pack per request, in order.
async fn create_all(
    client: &PlantServiceClient<PlantChannel>,
    requests: &[pb::CreatePackRequest],
) -> Result<Vec<PackEnv>> {
    let mut packs = Vec::with_capacity(requests.len());
    for request in requests {
        packs.push(PackEnv::create(client.clone(), request.clone()).await?.0);
    }
    Ok(packs)
}

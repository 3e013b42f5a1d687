//! DDPG (Lillicrap et al. 2015): target networks, critic regression, policy gradient.

use super::files;
use super::networks::{Actor, Critic};
use super::optim::{Adam, FlatParams};
use super::replay::Batch;
use anyhow::{Context, Result};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::{self, Module};
use tch::{Device, Kind, Reduction, Tensor};

/// Learning hyperparameters; the defaults are the paper's (and its authors' code).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Actor hidden layer sizes.
    pub actor_hidden: [i64; 2],
    /// Critic hidden layer sizes (state layer, then the joined layer).
    pub critic_hidden: [i64; 2],
    /// Discount factor.
    pub gamma: f64,
    /// Actor learning rate (Adam).
    pub actor_lr: f64,
    /// Critic learning rate (Adam).
    pub critic_lr: f64,
    /// Soft target update rate.
    pub tau: f64,
    /// Clipped double Q (Fujimoto et al. 2018): a second critic, and targets bootstrap from
    /// the smaller of the two target critics. Without it the full-state critic overestimates
    /// an idle cell's value on the aged cell (Q > 0 with every reward <= 0) and the policy
    /// collapses to no current; see docs/study/report.md.
    pub twin_critics: bool,
    /// The actor's output before tanh is held within +-this by a quadratic penalty on the
    /// excess. Without it the policy gradient keeps pushing a saturated output outwards
    /// (Adam rescales the vanishing gradient, tanh' ~ 0), the pre-tanh output drifts to
    /// -12 to -17 on the aged cell, and no later gradient can bring it back; at 3,
    /// tanh' = 0.01 and the action still spans 99.5 % of its range. `inf`: no bound.
    pub pre_tanh_bound: f64,
    /// The critic's regression loss: Huber with this threshold on the TD error (quadratic
    /// within +-delta, linear beyond), so that a few huge penalties cannot dominate a
    /// minibatch's gradient; `inf`: mean squared error (the paper's).
    pub critic_huber_delta: f64,
    /// Critic updates per actor update; the targets move with the actor (TD3's delayed
    /// policy updates, Fujimoto et al. 2018: 2). 1: DDPG, every update moves both.
    pub policy_delay: u32,
    /// Standard deviation of the clipped Gaussian noise added to the target actor's action
    /// in the TD targets (TD3's target policy smoothing: 0.2), so that the critic cannot be
    /// exploited at a narrow peak; drawn from the training loop's generator, which the
    /// checkpoint holds (not libtorch's). 0: none (DDPG), and nothing is drawn.
    pub target_noise_std: f64,
    /// That noise is clipped to +-this (TD3: 0.5).
    pub target_noise_clip: f64,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            actor_hidden: [20, 20],
            critic_hidden: [100, 75],
            gamma: 0.99,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            tau: 1e-3,
            twin_critics: true,
            pre_tanh_bound: 3.0,
            critic_huber_delta: f64::INFINITY,
            policy_delay: 1,
            target_noise_std: 0.0,
            target_noise_clip: 0.5,
        }
    }
}

/// Actor, critic, their targets and optimisers.
pub struct Learner {
    config: LearnerConfig,
    obs_dim: i64,
    actor_vs: nn::VarStore,
    critic_vs: nn::VarStore,
    target_actor_vs: nn::VarStore,
    target_critic_vs: nn::VarStore,
    actor: Actor,
    critic: Critic,
    target_actor: Actor,
    target_critic: Critic,
    /// The second critic and its target, with clipped double Q.
    twin: Option<(Critic, Critic)>,
    /// Each var store's variables in one buffer: actor, critic(s), then their targets.
    actor_params: FlatParams,
    critic_params: FlatParams,
    target_actor_params: FlatParams,
    target_critic_params: FlatParams,
    actor_opt: Adam,
    critic_opt: Adam,
    /// Updates made (they decide which ones move the actor, see `policy_delay`); a resumed
    /// run sets it from its checkpoint ([`Learner::resume_at`]).
    updates: u64,
}

/// Losses of one update.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Losses {
    /// Mean squared TD error.
    pub critic: f64,
    /// Minus the mean Q of the policy's actions (NaN when this update left the actor alone).
    pub actor: f64,
}

/// Where the policy sits on a set of observations and how the critic slopes under it:
/// the signs of a policy that has saturated against a bound of its action range.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Probe {
    /// Mean actor output before tanh.
    pub pre_tanh_mean: f64,
    /// Fraction of observations whose pre-tanh output exceeds 2 in magnitude (tanh' < 0.08).
    pub saturated_frac: f64,
    /// Mean Q(s, mu(s)).
    pub q_mean: f64,
    /// Mean dQ/da at a = mu(s): the direction the critic pushes the policy.
    pub dq_da_mean: f64,
}

impl Probe {
    /// Before any probe: every field NaN.
    pub fn not_yet() -> Self {
        Self {
            pre_tanh_mean: f64::NAN,
            saturated_frac: f64::NAN,
            q_mean: f64::NAN,
            dq_da_mean: f64::NAN,
        }
    }
}

impl Learner {
    /// Fresh networks drawn from libtorch's RNG seeded with `seed`. That RNG is one for the
    /// whole process, so seeding and drawing hold a process-wide lock: a study's trials
    /// create learners on threads of their own, and two that start together would
    /// otherwise interleave their draws and start from networks no single run gives.
    pub fn new(config: LearnerConfig, obs_dim: usize, seed: u64) -> Result<Self> {
        static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _drawing = TORCH_RNG.lock().unwrap_or_else(|e| e.into_inner());
        tch::manual_seed(seed as i64);
        let obs_dim = obs_dim as i64;
        let actor_vs = nn::VarStore::new(Device::Cpu);
        let critic_vs = nn::VarStore::new(Device::Cpu);
        let mut target_actor_vs = nn::VarStore::new(Device::Cpu);
        let mut target_critic_vs = nn::VarStore::new(Device::Cpu);
        let actor = Actor::new(&actor_vs.root(), obs_dim, config.actor_hidden);
        let critic = Critic::new(&critic_vs.root(), obs_dim, config.critic_hidden);
        let target_actor = Actor::new(&target_actor_vs.root(), obs_dim, config.actor_hidden);
        let target_critic = Critic::new(&target_critic_vs.root(), obs_dim, config.critic_hidden);
        let twin = config.twin_critics.then(|| {
            (
                Critic::new(&(critic_vs.root() / "twin"), obs_dim, config.critic_hidden),
                Critic::new(
                    &(target_critic_vs.root() / "twin"),
                    obs_dim,
                    config.critic_hidden,
                ),
            )
        });
        target_actor_vs.copy(&actor_vs)?;
        target_critic_vs.copy(&critic_vs)?;
        let actor_params = FlatParams::new(&actor_vs);
        let critic_params = FlatParams::new(&critic_vs);
        let target_actor_params = FlatParams::new(&target_actor_vs);
        let target_critic_params = FlatParams::new(&target_critic_vs);
        let actor_opt = Adam::new(&actor_params, config.actor_lr);
        let critic_opt = Adam::new(&critic_params, config.critic_lr);
        Ok(Self {
            config,
            obs_dim,
            actor_vs,
            critic_vs,
            target_actor_vs,
            target_critic_vs,
            actor,
            critic,
            target_actor,
            target_critic,
            twin,
            actor_params,
            critic_params,
            target_actor_params,
            target_critic_params,
            actor_opt,
            critic_opt,
            updates: 0,
        })
    }

    /// Policy actions in [-1, 1] for `n` observations (row-major), without noise.
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        let n = obs.len() as i64 / self.obs_dim;
        tch::no_grad(|| {
            Vec::<f32>::from(
                &self
                    .actor
                    .forward(&Tensor::of_slice(obs).view([n, self.obs_dim]))
                    .view([-1]),
            )
        })
    }

    /// The same actions as [`Learner::act`], each computed from its own row alone, so that
    /// a cell's action is the same to the bit whatever else is in its batch: BLAS sums a
    /// one-row product in another order than a many-row one (about 1e-14 relative), and an
    /// evaluation of one start must give what the run's evaluation of many recorded.
    pub fn act_each(&self, obs: &[f32]) -> Vec<f32> {
        let dim = self.obs_dim as usize;
        obs.chunks_exact(dim)
            .flat_map(|row| self.act(row))
            .collect()
    }

    /// Updates made so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Continues the count of updates of a checkpointed run at `updates`, so that the same
    /// updates as in the uninterrupted run move the actor (see `policy_delay`).
    pub fn resume_at(&mut self, updates: u64) {
        self.updates = updates;
    }

    /// One DDPG update on a minibatch, target smoothing noise (if any) drawn from `rng`;
    /// then the targets move by tau.
    pub fn update(&mut self, b: &Batch, rng: &mut impl Rng) -> Losses {
        let n = b.rewards.len() as i64;
        let obs = Tensor::of_slice(&b.obs).view([n, self.obs_dim]);
        let next_obs = Tensor::of_slice(&b.next_obs).view([n, self.obs_dim]);
        let actions = Tensor::of_slice(&b.actions).view([n, 1]);
        let rewards = Tensor::of_slice(&b.rewards).view([n, 1]);
        let not_done = Tensor::of_slice(&b.not_done).view([n, 1]);
        let target = self.td_targets(&rewards, &next_obs, &not_done, rng);
        let mut critic_loss = self.regression_loss(&self.critic.q(&obs, &actions), &target);
        if let Some((c2, _)) = &self.twin {
            critic_loss += self.regression_loss(&c2.q(&obs, &actions), &target);
        }
        self.critic_opt.step(&mut self.critic_params, &critic_loss);
        self.updates += 1;
        if self.updates % u64::from(self.config.policy_delay.max(1)) != 0 {
            return Losses {
                critic: critic_loss.double_value(&[]),
                actor: f64::NAN,
            };
        }
        let pre = self.actor.pre_tanh(&obs);
        let mut actor_loss = -self.critic.q(&obs, &pre.tanh()).mean(Kind::Float);
        let bound = self.config.pre_tanh_bound;
        if bound.is_finite() {
            // The mean squared distance of the output from [-bound, bound].
            let inside = pre.clamp(-bound, bound).detach();
            actor_loss += pre.mse_loss(&inside, Reduction::Mean);
        }
        self.actor_opt.step(&mut self.actor_params, &actor_loss);
        self.soft_update();
        Losses {
            critic: critic_loss.double_value(&[]),
            actor: actor_loss.double_value(&[]),
        }
    }

    /// The critic's loss of `q` against the TD targets (see `critic_huber_delta`).
    fn regression_loss(&self, q: &Tensor, target: &Tensor) -> Tensor {
        let delta = self.config.critic_huber_delta;
        if delta.is_finite() {
            q.huber_loss(target, Reduction::Mean, delta)
        } else {
            q.mse_loss(target, Reduction::Mean)
        }
    }

    /// y = r + gamma (1 - terminated) Q'(s', mu'(s')), Q' the smaller of the two target
    /// critics with twin critics: a truncated step still bootstraps.
    fn td_targets(
        &self,
        rewards: &Tensor,
        next_obs: &Tensor,
        not_done: &Tensor,
        rng: &mut impl Rng,
    ) -> Tensor {
        tch::no_grad(|| {
            let mut next_a = self.target_actor.forward(next_obs);
            let (std, clip) = (self.config.target_noise_std, self.config.target_noise_clip);
            if std > 0.0 {
                let unit: Vec<f32> = (0..next_a.numel())
                    .map(|_| rng.sample(StandardNormal))
                    .collect();
                let unit = Tensor::of_slice(&unit).view_as(&next_a);
                let noise = (unit * std).clamp(-clip, clip);
                next_a = (next_a + noise).clamp(-1.0, 1.0);
            }
            let mut next_q = self.target_critic.q(next_obs, &next_a);
            if let Some((_, target_twin)) = &self.twin {
                next_q = next_q.minimum(&target_twin.q(next_obs, &next_a));
            }
            rewards + next_q * not_done * self.config.gamma
        })
    }

    /// Probes the networks on `obs` (row-major, normalised) without changing them.
    pub fn probe(&self, obs: &[f32]) -> Probe {
        let n = obs.len() as i64 / self.obs_dim;
        let obs = Tensor::of_slice(obs).view([n, self.obs_dim]);
        let pre = tch::no_grad(|| self.actor.pre_tanh(&obs));
        let action = pre.tanh().detach().set_requires_grad(true);
        let q = self.critic.q(&obs, &action);
        let grads = Tensor::run_backward(&[q.sum(Kind::Float)], &[&action], false, false);
        Probe {
            pre_tanh_mean: pre.mean(Kind::Float).double_value(&[]),
            saturated_frac: pre
                .abs()
                .gt(2.0)
                .to_kind(Kind::Float)
                .mean(Kind::Float)
                .double_value(&[]),
            q_mean: q.mean(Kind::Float).double_value(&[]),
            dq_da_mean: grads[0].mean(Kind::Float).double_value(&[]),
        }
    }

    /// theta' <- tau theta + (1 - tau) theta', on each network's buffer at once.
    fn soft_update(&mut self) {
        let tau = self.config.tau;
        self.target_actor_params
            .lerp_towards(&self.actor_params, tau);
        self.target_critic_params
            .lerp_towards(&self.critic_params, tau);
    }

    /// Writes `actor.ot`, `critic.ot` and their targets into `dir`, each atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        for (name, vs) in [
            ("actor.ot", &self.actor_vs),
            ("critic.ot", &self.critic_vs),
            ("target_actor.ot", &self.target_actor_vs),
            ("target_critic.ot", &self.target_critic_vs),
        ] {
            let tmp = dir.join(format!(".{name}.tmp"));
            vs.save(&tmp)
                .with_context(|| format!("cannot write {}", tmp.display()))?;
            std::fs::rename(&tmp, dir.join(name))?;
        }
        Ok(())
    }

    /// Loads the networks saved by [`Learner::save`] (targets too, when present), each
    /// file's shapes checked first (see [`files::load_into`]).
    pub fn load(&mut self, dir: &Path) -> Result<()> {
        files::load_into(&mut self.actor_vs, &dir.join("actor.ot"))?;
        if dir.join("critic.ot").exists() {
            files::load_into(&mut self.critic_vs, &dir.join("critic.ot"))?;
        }
        match (dir.join("target_actor.ot"), dir.join("target_critic.ot")) {
            (a, c) if a.exists() && c.exists() => {
                files::load_into(&mut self.target_actor_vs, &a)?;
                files::load_into(&mut self.target_critic_vs, &c)?;
            }
            _ => {
                self.target_actor_vs.copy(&self.actor_vs)?;
                self.target_critic_vs.copy(&self.critic_vs)?;
            }
        }
        Ok(())
    }

    /// Writes both optimisers' state (moments, step counts) to `path`.
    pub fn save_optimisers(&self, path: &Path) -> Result<()> {
        let mut named = self.actor_opt.state("actor");
        named.extend(self.critic_opt.state("critic"));
        Tensor::save_multi(&named, path).with_context(|| format!("cannot write {}", path.display()))
    }

    /// Restores the optimisers written by [`Learner::save_optimisers`].
    pub fn load_optimisers(&mut self, path: &Path) -> Result<()> {
        let named: Vec<(String, Tensor)> = files::read_tensors(path)?.into_iter().collect();
        self.actor_opt.restore("actor", &named)?;
        self.critic_opt.restore("critic", &named)
    }

    /// Loads only an actor file (for evaluation), its shapes checked first.
    pub fn load_actor(&mut self, path: &Path) -> Result<()> {
        files::load_into(&mut self.actor_vs, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, SeedableRng};

    /// The generator of the target smoothing noise in these tests.
    fn rng() -> StdRng {
        StdRng::seed_from_u64(7)
    }

    fn batch(n: usize, terminal: bool) -> Batch {
        Batch {
            obs: vec![0.1; n * 2],
            actions: vec![0.5; n],
            rewards: vec![1.0; n],
            next_obs: vec![0.2; n * 2],
            not_done: vec![if terminal { 0.0 } else { 1.0 }; n],
        }
    }

    #[test]
    fn targets_move_by_tau_towards_the_online_networks() {
        let mut l = Learner::new(LearnerConfig::default(), 2, 0).unwrap();
        let before: Vec<f32> = Vec::from(&l.target_actor_vs.variables()["out.weight"].view([-1]));
        l.update(&batch(64, false), &mut rng());
        let online: Vec<f32> = Vec::from(&l.actor_vs.variables()["out.weight"].view([-1]));
        let after: Vec<f32> = Vec::from(&l.target_actor_vs.variables()["out.weight"].view([-1]));
        for ((b, o), a) in before.iter().zip(&online).zip(&after) {
            let expected = 1e-3 * o + (1.0 - 1e-3) * b;
            assert!((a - expected).abs() < 1e-7, "{a} vs {expected}");
        }
    }

    #[test]
    fn a_terminal_transition_does_not_bootstrap() {
        // With the same single transition repeated, the critic regresses to r when terminal
        // and towards r + gamma Q' otherwise; Q' > 0 here once the critic has learnt r > 0.
        let fit = |terminal: bool| {
            let mut l = Learner::new(
                LearnerConfig {
                    critic_lr: 1e-2,
                    ..LearnerConfig::default()
                },
                2,
                1,
            )
            .unwrap();
            let (b, mut draws) = (batch(64, terminal), rng());
            for _ in 0..1500 {
                l.update(&b, &mut draws);
            }
            let obs = Tensor::of_slice(&b.obs[..2]).view([1, 2]);
            let act = Tensor::of_slice(&b.actions[..1]).view([1, 1]);
            tch::no_grad(|| l.critic.q(&obs, &act).double_value(&[0, 0]))
        };
        let q_terminal = fit(true);
        let q_bootstrap = fit(false);
        assert!((q_terminal - 1.0).abs() < 0.05, "terminal Q {q_terminal}");
        assert!(q_bootstrap > 1.5, "bootstrapped Q {q_bootstrap}");
    }

    #[test]
    fn with_a_policy_delay_of_two_the_actor_and_targets_move_on_every_second_update() {
        let config = LearnerConfig {
            policy_delay: 2,
            ..LearnerConfig::default()
        };
        let mut l = Learner::new(config, 2, 3).unwrap();
        let weights =
            |vs: &nn::VarStore| Vec::<f32>::from(&vs.variables()["out.weight"].view([-1]));
        let (b, mut draws) = (batch(64, false), rng());
        let (actor0, target0) = (weights(&l.actor_vs), weights(&l.target_actor_vs));
        let critic0 = weights(&l.critic_vs);
        let first = l.update(&b, &mut draws);
        assert!(
            first.actor.is_nan(),
            "the first update reports no actor loss"
        );
        assert_eq!(weights(&l.actor_vs), actor0, "the actor waits");
        assert_eq!(weights(&l.target_actor_vs), target0, "the targets wait");
        assert_ne!(
            weights(&l.critic_vs),
            critic0,
            "the critic moves every update"
        );
        let second = l.update(&b, &mut draws);
        assert!(second.actor.is_finite());
        assert_ne!(
            weights(&l.actor_vs),
            actor0,
            "the second update moves the actor"
        );
        assert_ne!(weights(&l.target_actor_vs), target0, "and the targets");
    }

    #[test]
    fn target_smoothing_noise_is_clipped_and_keeps_actions_in_range() {
        // With noise of std 10 clipped at 0.5, almost every draw is clipped: each target
        // action is the target actor's shifted by exactly -0.5 or +0.5 (then clamped to
        // [-1, 1]), so each TD target equals one of the two shifted actions' targets.
        let config = LearnerConfig {
            target_noise_std: 10.0,
            target_noise_clip: 0.5,
            twin_critics: false,
            ..LearnerConfig::default()
        };
        let l = Learner::new(config, 2, 5).unwrap();
        let b = batch(256, false);
        let t = |x: &[f32]| Tensor::of_slice(x).view([256, -1]);
        let (obs, r, nd) = (t(&b.next_obs), t(&b.rewards), t(&b.not_done));
        let a = tch::no_grad(|| l.target_actor.forward(&obs));
        let shifted = |d: f64| {
            tch::no_grad(|| &r + l.target_critic.q(&obs, &(&a + d).clamp(-1.0, 1.0)) * 0.99)
        };
        let (lo, hi) = (shifted(-0.5), shifted(0.5));
        let got = l.td_targets(&r, &obs, &nd, &mut rng());
        let dist = (&got - &lo).abs().minimum(&(&got - &hi).abs());
        let far = dist.max().double_value(&[]);
        // About 4 % of N(0, 10) draws fall inside +-0.5: allow them, no more.
        let inside = dist.gt(1e-6).sum(Kind::Int64).int64_value(&[]);
        assert!(
            inside <= 30,
            "{inside} of 256 targets not at a clipped shift (max {far})"
        );
        let at_hi = (&got - &hi)
            .abs()
            .lt(1e-6)
            .sum(Kind::Int64)
            .int64_value(&[]);
        let at_lo = (&got - &lo)
            .abs()
            .lt(1e-6)
            .sum(Kind::Int64)
            .int64_value(&[]);
        assert!(at_hi > 50 && at_lo > 50, "shifts: {at_lo} down, {at_hi} up");
    }

    #[test]
    fn target_smoothing_draws_from_the_given_generator_only() {
        // The same generator state gives the same targets whatever libtorch's RNG did in
        // between; another state gives others. So a checkpoint that holds the generator
        // resumes the smoothing exactly.
        let config = LearnerConfig {
            target_noise_std: 0.2,
            ..LearnerConfig::default()
        };
        let l = Learner::new(config, 2, 8).unwrap();
        let b = batch(32, false);
        let t = |x: &[f32]| Tensor::of_slice(x).view([32, -1]);
        let (obs, r, nd) = (t(&b.next_obs), t(&b.rewards), t(&b.not_done));
        let first = l.td_targets(&r, &obs, &nd, &mut rng());
        let _ = Tensor::randn(&[1000], (Kind::Float, Device::Cpu));
        let again = l.td_targets(&r, &obs, &nd, &mut rng());
        let other = l.td_targets(&r, &obs, &nd, &mut StdRng::seed_from_u64(8));
        assert_eq!(Vec::<f32>::from(&first), Vec::<f32>::from(&again));
        assert_ne!(Vec::<f32>::from(&first), Vec::<f32>::from(&other));
    }

    #[test]
    fn twin_targets_bootstrap_from_the_smaller_target_critic() {
        let l = Learner::new(LearnerConfig::default(), 2, 4).unwrap();
        let b = batch(8, false);
        let t = |x: &[f32]| Tensor::of_slice(x).view([8, -1]);
        let (obs, r, nd) = (t(&b.next_obs), t(&b.rewards), t(&b.not_done));
        let twin_q = |l: &Learner| {
            let a = l.target_actor.forward(&obs);
            let (c1, c2) = (&l.target_critic, &l.twin.as_ref().unwrap().1);
            (c1.q(&obs, &a), c2.q(&obs, &a))
        };
        for shift in [-5.0, 5.0] {
            // Move the twin's target below, then above, the first target critic.
            tch::no_grad(|| {
                let mut bias = l.target_critic_vs.variables()["twin.out.bias"].shallow_clone();
                let _ = bias.fill_(shift);
            });
            let (q1, q2) = twin_q(&l);
            let smaller = if shift < 0.0 { &q2 } else { &q1 };
            let expected = &r + smaller * 0.99;
            let got = l.td_targets(&r, &obs, &nd, &mut rng());
            let err = (got - expected).abs().max().double_value(&[]);
            assert!(err < 1e-6, "shift {shift}: target off by {err}");
        }
    }

    #[test]
    fn the_pre_tanh_bound_stops_a_saturated_actor_from_drifting_outwards() {
        // Reward = 10 a on terminal steps: the critic learns Q = 10 a and pushes the actor
        // to a = 1 for ever. Without the bound Adam keeps moving the saturated output
        // outwards; with it the output settles where the pull of the vanishing Q gradient
        // (10 tanh'(z) ~ 0.1 at z = 3) meets the penalty's 2 (z - 3), i.e. near 3.05.
        let drift = |bound: f64| {
            let config = LearnerConfig {
                actor_lr: 1e-2,
                critic_lr: 1e-2,
                pre_tanh_bound: bound,
                ..LearnerConfig::default()
            };
            let mut l = Learner::new(config, 2, 6).unwrap();
            let actions: Vec<f32> = (0..64).map(|i| i as f32 / 31.5 - 1.0).collect();
            let b = Batch {
                rewards: actions.iter().map(|a| 10.0 * a).collect(),
                actions,
                ..batch(64, true)
            };
            let mut draws = rng();
            for _ in 0..3000 {
                l.update(&b, &mut draws);
            }
            let obs = Tensor::of_slice(&b.obs[..2]).view([1, 2]);
            tch::no_grad(|| l.actor.pre_tanh(&obs).double_value(&[0, 0]))
        };
        let free = drift(f64::INFINITY);
        let bounded = drift(3.0);
        assert!(free > 6.0, "unbounded pre-tanh output {free}");
        assert!(
            (2.5..3.3).contains(&bounded),
            "bounded pre-tanh output {bounded}"
        );
    }

    #[test]
    fn final_layers_start_small_and_actions_stay_in_range() {
        let l = Learner::new(LearnerConfig::default(), 3, 2).unwrap();
        let w: Vec<f32> = Vec::from(&l.actor_vs.variables()["out.weight"].view([-1]));
        assert!(w.iter().all(|x| x.abs() <= 3e-3));
        let a = l.act(&[100.0, -50.0, 3.0, 0.0, 0.0, 0.0]);
        assert_eq!(a.len(), 2);
        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)));
    }

    #[test]
    fn learners_created_together_on_many_threads_start_as_one_created_alone() {
        // A study's trials create learners on threads of their own at the same moment;
        // libtorch's RNG is one per process, so without the lock in `new` one thread's
        // seeding lands between another's draws and both start from other networks.
        let weights = |l: &Learner| {
            let mut named: Vec<_> = l.critic_vs.variables().into_iter().collect();
            named.sort_by(|a, b| a.0.cmp(&b.0));
            named
                .iter()
                .flat_map(|(_, t)| Vec::<f32>::from(&t.view([-1])))
                .collect::<Vec<f32>>()
        };
        let alone = weights(&Learner::new(LearnerConfig::default(), 61, 9).unwrap());
        let threads = 4;
        let start = std::sync::Barrier::new(threads);
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    scope.spawn(|| {
                        (0..300)
                            .map(|_| {
                                start.wait();
                                weights(&Learner::new(LearnerConfig::default(), 61, 9).unwrap())
                            })
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            for h in handles {
                for w in h.join().unwrap() {
                    assert!(
                        w == alone,
                        "a learner created beside others started elsewhere"
                    );
                }
            }
        });
    }
}

//! A ring-buffer replay memory of transitions, sampled uniformly.

use rand::Rng;

/// One transition `(s, a, r, s', terminated)`; a truncated transition is stored with
/// `terminated = false`, so that it bootstraps.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition<'a> {
    /// Observation before the action (normalised).
    pub obs: &'a [f32],
    /// Action in [-1, 1].
    pub action: f32,
    /// Reward.
    pub reward: f32,
    /// Observation after the action (the final one, for a finished episode).
    pub next_obs: &'a [f32],
    /// True when the episode ended in a terminal state (no bootstrap).
    pub terminated: bool,
}

/// A minibatch in flat row-major arrays, ready to become tensors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// `n x obs_dim` observations.
    pub obs: Vec<f32>,
    /// `n` actions.
    pub actions: Vec<f32>,
    /// `n` rewards.
    pub rewards: Vec<f32>,
    /// `n x obs_dim` next observations.
    pub next_obs: Vec<f32>,
    /// `n` values of `1 - terminated`.
    pub not_done: Vec<f32>,
}

/// Fixed-capacity replay memory; the oldest transitions are overwritten first.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    obs_dim: usize,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    not_done: Vec<f32>,
}

impl ReplayBuffer {
    /// An empty buffer for observations of `obs_dim` values.
    pub fn new(capacity: usize, obs_dim: usize) -> Self {
        assert!(capacity > 0 && obs_dim > 0);
        Self {
            obs_dim,
            capacity,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity],
            rewards: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            not_done: vec![0.0; capacity],
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Stores a transition, overwriting the oldest when full.
    pub fn push(&mut self, t: Transition<'_>) {
        let d = self.obs_dim;
        assert_eq!(t.obs.len(), d);
        assert_eq!(t.next_obs.len(), d);
        let i = self.next;
        self.obs[i * d..(i + 1) * d].copy_from_slice(t.obs);
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(t.next_obs);
        self.actions[i] = t.action;
        self.rewards[i] = t.reward;
        self.not_done[i] = if t.terminated { 0.0 } else { 1.0 };
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// `n` transitions drawn uniformly with replacement into `out`.
    pub fn sample(&self, n: usize, rng: &mut impl Rng, out: &mut Batch) {
        assert!(self.len > 0, "sampling an empty buffer");
        let d = self.obs_dim;
        out.obs.clear();
        out.actions.clear();
        out.rewards.clear();
        out.next_obs.clear();
        out.not_done.clear();
        for _ in 0..n {
            let i = rng.gen_range(0..self.len);
            out.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            out.actions.push(self.actions[i]);
            out.rewards.push(self.rewards[i]);
            out.not_done.push(self.not_done[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, SeedableRng};

    fn t(x: f32, terminated: bool) -> (Vec<f32>, Vec<f32>, f32, bool) {
        (vec![x, -x], vec![x + 1.0, -x - 1.0], x, terminated)
    }

    #[test]
    fn overwrites_the_oldest_and_keeps_fields_together() {
        let mut buf = ReplayBuffer::new(3, 2);
        for k in 0..5 {
            let (o, n, r, d) = t(k as f32, k % 2 == 0);
            buf.push(Transition {
                obs: &o,
                action: r / 10.0,
                reward: r,
                next_obs: &n,
                terminated: d,
            });
        }
        assert_eq!(buf.len(), 3);
        let mut rng = StdRng::seed_from_u64(1);
        let mut b = Batch::default();
        buf.sample(200, &mut rng, &mut b);
        let mut seen: Vec<f32> = b.rewards.clone();
        seen.sort_by(f32::total_cmp);
        seen.dedup();
        assert_eq!(seen, vec![2.0, 3.0, 4.0], "only the three newest remain");
        for k in 0..200 {
            let r = b.rewards[k];
            assert_eq!(b.obs[2 * k], r);
            assert_eq!(b.next_obs[2 * k], r + 1.0);
            assert_eq!(b.actions[k], r / 10.0);
            assert_eq!(b.not_done[k], if (r as i32) % 2 == 0 { 0.0 } else { 1.0 });
        }
    }

    #[test]
    fn sampling_is_reproducible_from_the_seed() {
        let mut buf = ReplayBuffer::new(10, 2);
        for k in 0..10 {
            let (o, n, r, d) = t(k as f32, false);
            buf.push(Transition {
                obs: &o,
                action: 0.0,
                reward: r,
                next_obs: &n,
                terminated: d,
            });
        }
        let (mut a, mut b) = (Batch::default(), Batch::default());
        buf.sample(32, &mut StdRng::seed_from_u64(9), &mut a);
        buf.sample(32, &mut StdRng::seed_from_u64(9), &mut b);
        assert_eq!(a, b);
    }
}

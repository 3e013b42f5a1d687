//! A ring-buffer replay memory of transitions, sampled uniformly; transitions of an episode
//! cut short (its plant lost) can be discarded without moving the others.

use anyhow::{ensure, Context, Result};
use rand::Rng;
use std::io::{Read, Write};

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

/// Fixed-capacity replay memory; the oldest transitions are overwritten first. Every push
/// gets a serial number (pushes before it); a discarded slot stays in the ring but is never
/// sampled, so a buffer that discards nothing draws exactly as a plain ring buffer would.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    obs_dim: usize,
    capacity: usize,
    /// Transitions pushed since the buffer was created.
    pushed: u64,
    /// Slots holding a transition that may be sampled.
    valid_len: usize,
    valid: Vec<bool>,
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
            pushed: 0,
            valid_len: 0,
            valid: vec![false; capacity],
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity],
            rewards: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            not_done: vec![0.0; capacity],
        }
    }

    /// Transitions held that may be sampled.
    pub fn len(&self) -> usize {
        self.valid_len
    }

    /// Slots filled, discarded ones included.
    fn filled(&self) -> usize {
        self.pushed.min(self.capacity as u64) as usize
    }

    /// Stores a transition, overwriting the oldest when full; returns its serial number.
    pub fn push(&mut self, t: Transition<'_>) -> u64 {
        let d = self.obs_dim;
        assert_eq!(t.obs.len(), d);
        assert_eq!(t.next_obs.len(), d);
        let i = (self.pushed % self.capacity as u64) as usize;
        self.obs[i * d..(i + 1) * d].copy_from_slice(t.obs);
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(t.next_obs);
        self.actions[i] = t.action;
        self.rewards[i] = t.reward;
        self.not_done[i] = if t.terminated { 0.0 } else { 1.0 };
        if !self.valid[i] {
            self.valid[i] = true;
            self.valid_len += 1;
        }
        self.pushed += 1;
        self.pushed - 1
    }

    /// Discards the transitions of these serial numbers that are still held.
    pub fn discard(&mut self, serials: &[u64]) {
        for &serial in serials {
            if serial < self.pushed && self.pushed - serial <= self.capacity as u64 {
                let i = (serial % self.capacity as u64) as usize;
                if std::mem::take(&mut self.valid[i]) {
                    self.valid_len -= 1;
                }
            }
        }
    }

    /// `n` transitions drawn uniformly with replacement into `out`.
    pub fn sample(&self, n: usize, rng: &mut impl Rng, out: &mut Batch) {
        assert!(self.valid_len > 0, "sampling an empty buffer");
        let d = self.obs_dim;
        out.obs.clear();
        out.actions.clear();
        out.rewards.clear();
        out.next_obs.clear();
        out.not_done.clear();
        let filled = self.filled();
        for _ in 0..n {
            // Redraw over discarded slots: with none, one draw per transition as ever.
            let i = loop {
                let i = rng.gen_range(0..filled);
                if self.valid[i] {
                    break i;
                }
            };
            out.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            out.actions.push(self.actions[i]);
            out.rewards.push(self.rewards[i]);
            out.not_done.push(self.not_done[i]);
        }
    }
}

/// First bytes of a saved buffer, then the format's version.
const MAGIC: &[u8; 8] = b"BSREPLAY";
/// Version of the saved layout.
const FORMAT: u32 = 1;

impl ReplayBuffer {
    /// Writes the buffer (its filled slots, validity and counters) in little-endian binary.
    pub fn save(&self, out: &mut impl Write) -> Result<()> {
        let (d, n) = (self.obs_dim, self.filled());
        out.write_all(MAGIC)?;
        out.write_all(&FORMAT.to_le_bytes())?;
        for v in [d as u64, self.capacity as u64, self.pushed] {
            out.write_all(&v.to_le_bytes())?;
        }
        for values in [
            &self.obs[..n * d],
            &self.next_obs[..n * d],
            &self.actions[..n],
            &self.rewards[..n],
            &self.not_done[..n],
        ] {
            let bytes: Vec<u8> = values.iter().flat_map(|x| x.to_le_bytes()).collect();
            out.write_all(&bytes)?;
        }
        let valid: Vec<u8> = self.valid[..n].iter().map(|&v| u8::from(v)).collect();
        out.write_all(&valid)?;
        Ok(())
    }

    /// Reads a buffer written by [`ReplayBuffer::save`]; its observation size and capacity
    /// must be `obs_dim` and `capacity`.
    pub fn load(input: &mut impl Read, capacity: usize, obs_dim: usize) -> Result<Self> {
        let mut magic = [0u8; 8];
        input
            .read_exact(&mut magic)
            .context("replay buffer: truncated")?;
        ensure!(&magic == MAGIC, "not a saved replay buffer");
        let mut word = [0u8; 4];
        input.read_exact(&mut word)?;
        let format = u32::from_le_bytes(word);
        ensure!(
            format == FORMAT,
            "replay buffer format {format}, {FORMAT} expected"
        );
        let mut header = [0u64; 3];
        for v in &mut header {
            let mut b = [0u8; 8];
            input.read_exact(&mut b)?;
            *v = u64::from_le_bytes(b);
        }
        let [saved_dim, saved_capacity, pushed] = header;
        ensure!(
            (saved_dim, saved_capacity) == (obs_dim as u64, capacity as u64),
            "the replay buffer holds {saved_dim}-value observations in {saved_capacity} slots; \
             the run has {obs_dim} and {capacity}"
        );
        let mut buf = Self::new(capacity, obs_dim);
        buf.pushed = pushed;
        let (d, n) = (obs_dim, buf.filled());
        for values in [
            &mut buf.obs[..n * d],
            &mut buf.next_obs[..n * d],
            &mut buf.actions[..n],
            &mut buf.rewards[..n],
            &mut buf.not_done[..n],
        ] {
            let mut bytes = vec![0u8; values.len() * 4];
            input
                .read_exact(&mut bytes)
                .context("replay buffer: truncated")?;
            for (x, b) in values.iter_mut().zip(bytes.chunks_exact(4)) {
                *x = f32::from_le_bytes(b.try_into().expect("4 bytes"));
            }
        }
        let mut valid = vec![0u8; n];
        input
            .read_exact(&mut valid)
            .context("replay buffer: truncated")?;
        for (v, &b) in buf.valid.iter_mut().zip(&valid) {
            *v = b == 1;
        }
        buf.valid_len = buf.valid.iter().filter(|&&v| v).count();
        Ok(buf)
    }
}

/// The serial numbers of each cell's transitions in its current episode, so that episodes
/// cut short can be taken out of the buffer.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OpenEpisodes {
    serials: Vec<Vec<u64>>,
}

impl OpenEpisodes {
    /// No episode open on any of `cells` cells.
    pub fn new(cells: usize) -> Self {
        Self {
            serials: vec![Vec::new(); cells],
        }
    }

    /// Cell `cell`'s episode gained the transition of serial number `serial`.
    pub fn record(&mut self, cell: usize, serial: u64) {
        self.serials[cell].push(serial);
    }

    /// Cell `cell`'s episode ended normally: its transitions stay.
    pub fn close(&mut self, cell: usize) {
        self.serials[cell].clear();
    }

    /// Every open episode was cut short: discards their transitions from `buffer`; returns
    /// how many episodes (with at least one transition) were cut.
    pub fn cut_all(&mut self, buffer: &mut ReplayBuffer) -> usize {
        let mut cut = 0;
        for serials in &mut self.serials {
            if !serials.is_empty() {
                buffer.discard(serials);
                serials.clear();
                cut += 1;
            }
        }
        cut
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

    fn push_value(buf: &mut ReplayBuffer, x: f32) -> u64 {
        let (o, n, r, d) = t(x, false);
        buf.push(Transition {
            obs: &o,
            action: 0.0,
            reward: r,
            next_obs: &n,
            terminated: d,
        })
    }

    #[test]
    fn discarded_transitions_are_never_sampled_and_others_draw_as_before() {
        let mut plain = ReplayBuffer::new(8, 2);
        let mut cut = ReplayBuffer::new(8, 2);
        let mut open = OpenEpisodes::new(2);
        for k in 0..6 {
            push_value(&mut plain, k as f32);
            let serial = push_value(&mut cut, k as f32);
            // Cell 0 (even values) finishes an episode after value 2; cell 1's stays open.
            open.record(k % 2, serial);
            if k == 2 {
                open.close(0);
            }
        }
        // Nothing discarded yet: the same draws as a plain ring buffer.
        let (mut a, mut b) = (Batch::default(), Batch::default());
        plain.sample(50, &mut StdRng::seed_from_u64(2), &mut a);
        cut.sample(50, &mut StdRng::seed_from_u64(2), &mut b);
        assert_eq!(a, b);
        assert_eq!(
            open.cut_all(&mut cut),
            2,
            "cell 0's second episode and cell 1's"
        );
        assert_eq!(
            cut.len(),
            2,
            "values 0 and 2 (cell 0's finished episode) remain"
        );
        cut.sample(200, &mut StdRng::seed_from_u64(3), &mut b);
        assert!(
            b.rewards.iter().all(|&r| r == 0.0 || r == 2.0),
            "{:?}",
            b.rewards
        );
        // A new push fills a slot; discarding an overwritten serial changes nothing.
        for k in 6..16 {
            push_value(&mut cut, k as f32);
        }
        assert_eq!(cut.len(), 8);
        cut.discard(&[1, 3]);
        assert_eq!(cut.len(), 8, "serials 1 and 3 were overwritten long ago");
    }

    #[test]
    fn a_saved_buffer_loads_bit_for_bit() {
        let mut buf = ReplayBuffer::new(5, 2);
        let serials: Vec<u64> = (0..7)
            .map(|k| push_value(&mut buf, k as f32 * 0.1))
            .collect();
        buf.discard(&serials[5..6]);
        let mut bytes = Vec::new();
        buf.save(&mut bytes).unwrap();
        let back = ReplayBuffer::load(&mut bytes.as_slice(), 5, 2).unwrap();
        assert_eq!(
            (back.pushed, back.valid_len, &back.valid),
            (buf.pushed, buf.valid_len, &buf.valid)
        );
        let (mut a, mut b) = (Batch::default(), Batch::default());
        buf.sample(64, &mut StdRng::seed_from_u64(4), &mut a);
        back.sample(64, &mut StdRng::seed_from_u64(4), &mut b);
        assert_eq!(a, b);
        assert!(ReplayBuffer::load(&mut bytes.as_slice(), 6, 2).is_err());
        assert!(ReplayBuffer::load(&mut &bytes[..bytes.len() - 1], 5, 2).is_err());
    }
}

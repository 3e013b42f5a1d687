//! Exploration noise added to the actor's tanh output during training only.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Which exploration noise to use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum NoiseConfig {
    /// Independent N(0, std) per step, clipped to +-clip (the authors' choice).
    Gaussian {
        /// Standard deviation.
        std: f64,
        /// Clip magnitude.
        clip: f64,
    },
    /// Ornstein-Uhlenbeck: dx = theta (0 - x) dt + sigma sqrt(dt) N(0, 1), per cell.
    OrnsteinUhlenbeck {
        /// Mean reversion rate.
        theta: f64,
        /// Volatility.
        sigma: f64,
        /// Time step of the process.
        dt: f64,
    },
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self::Gaussian {
            std: 0.1,
            clip: 0.3,
        }
    }
}

impl std::fmt::Display for NoiseConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Gaussian { std, clip } => write!(f, "Gaussian, std {std}, clip {clip}"),
            Self::OrnsteinUhlenbeck { theta, sigma, dt } => {
                write!(
                    f,
                    "Ornstein-Uhlenbeck, theta {theta}, sigma {sigma}, dt {dt}"
                )
            }
        }
    }
}

/// Noise state for a vector of independent cells.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    config: NoiseConfig,
    state: Vec<f64>,
}

impl Noise {
    /// Noise for `cells` parallel episodes.
    pub fn new(config: NoiseConfig, cells: usize) -> Self {
        Self {
            config,
            state: vec![0.0; cells],
        }
    }

    /// Restarts cell `i`'s process (OU) at the start of its episode.
    pub fn reset(&mut self, i: usize) {
        self.state[i] = 0.0;
    }

    /// The next noise sample for cell `i`.
    pub fn sample(&mut self, i: usize, rng: &mut impl Rng) -> f64 {
        let unit = Normal::new(0.0, 1.0).expect("unit normal");
        match self.config {
            NoiseConfig::Gaussian { std, clip } => (std * unit.sample(rng)).clamp(-clip, clip),
            NoiseConfig::OrnsteinUhlenbeck { theta, sigma, dt } => {
                let x = &mut self.state[i];
                *x += -theta * *x * dt + sigma * dt.sqrt() * unit.sample(rng);
                *x
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, SeedableRng};

    #[test]
    fn gaussian_noise_has_its_std_and_respects_the_clip() {
        let mut n = Noise::new(
            NoiseConfig::Gaussian {
                std: 0.1,
                clip: 0.3,
            },
            1,
        );
        let mut rng = StdRng::seed_from_u64(3);
        let xs: Vec<f64> = (0..20_000).map(|_| n.sample(0, &mut rng)).collect();
        assert!(xs.iter().all(|x| x.abs() <= 0.3));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let std = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        // 20,000 samples: the standard error of the std is 0.1 / sqrt(40,000) = 5e-4;
        // clipping at 3 sigma removes 0.3 % of the mass (std 0.0986).
        assert!(
            mean.abs() < 3e-3 && (std - 0.0986).abs() < 3e-3,
            "mean {mean} std {std}"
        );
    }

    #[test]
    fn ou_noise_is_correlated_and_mean_reverting() {
        let mut n = Noise::new(
            NoiseConfig::OrnsteinUhlenbeck {
                theta: 0.15,
                sigma: 0.2,
                dt: 1.0,
            },
            2,
        );
        let mut rng = StdRng::seed_from_u64(5);
        let xs: Vec<f64> = (0..20_000).map(|_| n.sample(0, &mut rng)).collect();
        let lag1: f64 =
            xs.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / xs.iter().map(|x| x * x).sum::<f64>();
        // AR(1) with coefficient 1 - theta dt = 0.85.
        assert!((lag1 - 0.85).abs() < 0.03, "lag-1 autocorrelation {lag1}");
        n.reset(0);
        assert_eq!(n.state[0], 0.0);
        assert_eq!(n.state[1], 0.0, "cells are independent");
    }
}

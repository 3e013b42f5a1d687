//! The paper's actor (20-20, tanh) and critic (100, then action joined, 75).

use tch::nn::{self, Module};
use tch::Tensor;

/// Final layers start in [-FINAL_INIT, FINAL_INIT], so early outputs are near zero.
pub const FINAL_INIT: f64 = 3e-3;

fn final_layer(path: nn::Path, inputs: i64, outputs: i64) -> nn::Linear {
    let init = nn::Init::Uniform {
        lo: -FINAL_INIT,
        up: FINAL_INIT,
    };
    nn::linear(
        path,
        inputs,
        outputs,
        nn::LinearConfig {
            ws_init: init,
            bs_init: Some(init),
            bias: true,
        },
    )
}

/// `x W^T + b` in one libtorch op (addmm); `nn::Linear`'s forward takes a matmul and an add,
/// each with its own autograd node.
fn affine(x: &Tensor, layer: &nn::Linear) -> Tensor {
    x.linear(&layer.ws, layer.bs.as_ref())
}

/// Deterministic policy mu(s) in [-1, 1].
#[derive(Debug)]
pub struct Actor {
    l1: nn::Linear,
    l2: nn::Linear,
    out: nn::Linear,
}

impl Actor {
    /// The actor under `path`, for observations of `obs_dim` and hidden sizes `hidden`.
    pub fn new(path: &nn::Path, obs_dim: i64, hidden: [i64; 2]) -> Self {
        Self {
            l1: nn::linear(path / "l1", obs_dim, hidden[0], Default::default()),
            l2: nn::linear(path / "l2", hidden[0], hidden[1], Default::default()),
            out: final_layer(path / "out", hidden[1], 1),
        }
    }
}

impl Actor {
    /// The output layer before tanh: where it saturates, the policy gradient vanishes.
    pub fn pre_tanh(&self, obs: &Tensor) -> Tensor {
        let h = affine(obs, &self.l1).relu();
        affine(&affine(&h, &self.l2).relu(), &self.out)
    }
}

impl Module for Actor {
    fn forward(&self, obs: &Tensor) -> Tensor {
        self.pre_tanh(obs).tanh()
    }
}

/// Action value Q(s, a): the state through the first layer, the action joined before the second.
#[derive(Debug)]
pub struct Critic {
    l1: nn::Linear,
    l2: nn::Linear,
    out: nn::Linear,
}

impl Critic {
    /// The critic under `path` with hidden sizes `hidden`.
    pub fn new(path: &nn::Path, obs_dim: i64, hidden: [i64; 2]) -> Self {
        Self {
            l1: nn::linear(path / "l1", obs_dim, hidden[0], Default::default()),
            l2: nn::linear(path / "l2", hidden[0] + 1, hidden[1], Default::default()),
            out: final_layer(path / "out", hidden[1], 1),
        }
    }

    /// Q for a batch of observations `[n, obs_dim]` and actions `[n, 1]`.
    pub fn q(&self, obs: &Tensor, action: &Tensor) -> Tensor {
        let h = affine(obs, &self.l1).relu();
        let joined = Tensor::cat(&[h, action.shallow_clone()], 1);
        affine(&affine(&joined, &self.l2).relu(), &self.out)
    }
}

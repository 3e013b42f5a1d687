//! A network's parameters in one flat buffer, and Adam on that buffer. libtorch's own
//! `torch::optim::Adam` spends about ten operations per variable and step (and looks each
//! variable's state up by a formatted pointer string); on a flat buffer a step is ten
//! operations in all, in libtorch's order, and the soft target update three.

use anyhow::{ensure, Context, Result};
use tch::{nn, Tensor};

/// Adam's first-moment decay (libtorch's default).
const BETA1: f64 = 0.9;
/// Adam's second-moment decay (libtorch's default).
const BETA2: f64 = 0.999;
/// Adam's denominator offset (libtorch's default).
const EPS: f64 = 1e-8;

/// The variables of a var store, moved into one contiguous buffer.
pub struct FlatParams {
    /// The variables in name order, each a view into `flat`.
    vars: Vec<Tensor>,
    /// Their values end to end.
    flat: Tensor,
}

impl FlatParams {
    /// Moves the variables of `vs` into one buffer, values unchanged. The networks built on
    /// `vs` hold the same variables, so they read and train the buffer from then on; loading
    /// and copying var stores write into it too (both copy in place).
    pub fn new(vs: &nn::VarStore) -> Self {
        let mut named: Vec<_> = vs.variables().into_iter().collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let mut vars: Vec<Tensor> = named.into_iter().map(|(_, t)| t).collect();
        let flat = tch::no_grad(|| Tensor::cat(&flattened(&vars), 0));
        let mut offset = 0;
        for var in &mut vars {
            let n = var.numel() as i64;
            var.set_data(&flat.narrow(0, offset, n).view(var.size().as_slice()));
            offset += n;
        }
        Self { vars, flat }
    }

    /// Moves every value by `tau` of the way towards `source` (a store of the same layout):
    /// the soft target update, in three whole-buffer operations.
    pub fn lerp_towards(&mut self, source: &FlatParams, tau: f64) {
        tch::no_grad(|| {
            self.flat *= 1.0 - tau;
            self.flat += &source.flat * tau;
        });
    }
}

fn flattened(tensors: &[Tensor]) -> Vec<Tensor> {
    tensors.iter().map(|t| t.view(-1)).collect()
}

/// Adam (Kingma & Ba 2015) as libtorch's `torch::optim::Adam` computes it with its defaults
/// (betas 0.9 and 0.999, eps 1e-8, no weight decay, no AMSGrad), on a [`FlatParams`]: the
/// same update up to round-off. Run it under [`FlushSubnormals`]: the moments of a weight
/// whose gradient is zero decay through the subnormal range, where arithmetic is slow.
pub struct Adam {
    lr: f64,
    exp_avg: Tensor,
    exp_avg_sq: Tensor,
    steps: i32,
}

impl Adam {
    /// Adam with learning rate `lr` and zero moments for `params`.
    pub fn new(params: &FlatParams, lr: f64) -> Self {
        Self {
            lr,
            exp_avg: params.flat.zeros_like(),
            exp_avg_sq: params.flat.zeros_like(),
            steps: 0,
        }
    }

    /// One step down the gradient of `loss` with respect to `params`. The gradient is
    /// computed for these parameters only and never accumulated into their `.grad`, so
    /// there is nothing to zero and no other network's weight gradients are computed.
    pub fn step(&mut self, params: &mut FlatParams, loss: &Tensor) {
        let grads = Tensor::run_backward(&[loss], &params.vars, false, false);
        let grad = Tensor::cat(&flattened(&grads), 0);
        self.steps += 1;
        let bias_correction1 = 1.0 - BETA1.powi(self.steps);
        let bias_correction2 = 1.0 - BETA2.powi(self.steps);
        tch::no_grad(|| {
            // (libtorch 1.13's `lerp_` is a scalar loop: multiply and add vectorise.)
            self.exp_avg *= BETA1;
            self.exp_avg += &grad * (1.0 - BETA1);
            self.exp_avg_sq *= BETA2;
            let _ = self.exp_avg_sq.addcmul_(&grad, &(&grad * (1.0 - BETA2)));
            let mut denom = self.exp_avg_sq.sqrt() / bias_correction2.sqrt();
            denom += EPS;
            let step = &self.exp_avg * (-self.lr / bias_correction1);
            let _ = params.flat.addcdiv_(&step, &denom);
        });
    }
}

impl Adam {
    /// Its state under `prefix`: both moments, and the step count that sets the bias
    /// correction.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        vec![
            (format!("{prefix}.exp_avg"), self.exp_avg.shallow_clone()),
            (
                format!("{prefix}.exp_avg_sq"),
                self.exp_avg_sq.shallow_clone(),
            ),
            (
                format!("{prefix}.steps"),
                Tensor::of_slice(&[i64::from(self.steps)]),
            ),
        ]
    }

    /// Takes back the state [`Adam::state`] gave under `prefix`, from `named`.
    pub fn restore(&mut self, prefix: &str, named: &[(String, Tensor)]) -> Result<()> {
        let get = |field: &str| {
            let name = format!("{prefix}.{field}");
            named
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| t)
                .with_context(|| format!("optimiser state lacks {name}"))
        };
        for (field, moment) in [
            ("exp_avg", &mut self.exp_avg),
            ("exp_avg_sq", &mut self.exp_avg_sq),
        ] {
            let saved = get(field)?;
            ensure!(
                saved.size() == moment.size() && saved.kind() == moment.kind(),
                "{prefix}.{field}: saved {:?} {:?}, the network has {:?} {:?}",
                saved.size(),
                saved.kind(),
                moment.size(),
                moment.kind()
            );
            *moment = saved.copy();
        }
        self.steps = i32::try_from(get("steps")?.int64_value(&[0]))
            .with_context(|| format!("{prefix}.steps out of range"))?;
        Ok(())
    }
}

/// Flushes subnormal floats to zero on this thread (x86 FTZ and DAZ) until dropped. Values
/// below 1.2e-38 become 0, a change far below round-off for every quantity here. x86 does
/// arithmetic on subnormals some 100 times slower, and a critic's dead units leave Adam
/// moments that decay by 0.9 a step: Adam's arithmetic over the critics, written as one Rust
/// loop, took 128 us a step instead of 16 without this. Not `Send`: the bits belong to the
/// thread that set them.
pub struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved_mxcsr: u32,
    not_send: std::marker::PhantomData<*const ()>,
}

/// MXCSR's flush-to-zero and denormals-are-zero bits.
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = 0x8040;

impl FlushSubnormals {
    /// Turns flushing on for the calling thread (a no-op off x86-64).
    #[allow(deprecated)] // _mm_getcsr/_mm_setcsr: the documented way to reach MXCSR
    pub fn on_this_thread() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
            // SAFETY: reading and setting MXCSR's FTZ/DAZ bits changes only how this
            // thread rounds subnormal results; no memory is touched.
            let saved_mxcsr = unsafe { _mm_getcsr() };
            unsafe { _mm_setcsr(saved_mxcsr | FTZ_DAZ) };
            Self {
                saved_mxcsr,
                not_send: std::marker::PhantomData,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Self {
            not_send: std::marker::PhantomData,
        }
    }
}

impl Drop for FlushSubnormals {
    #[allow(deprecated)]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as in `on_this_thread`: restores the thread's rounding mode.
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.saved_mxcsr)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::OptimizerConfig;
    use tch::{Device, Kind};

    fn store(seed: i64) -> (nn::VarStore, nn::Linear) {
        // Other tests seed libtorch's one generator concurrently: compare by copying, not
        // by seeding alike.
        tch::manual_seed(seed);
        let vs = nn::VarStore::new(Device::Cpu);
        let layer = nn::linear(vs.root() / "l", 3, 4, Default::default());
        (vs, layer)
    }

    fn values(vs: &nn::VarStore) -> Vec<f32> {
        let mut named: Vec<_> = vs.variables().into_iter().collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        named
            .iter()
            .flat_map(|(_, t)| Vec::<f32>::from(&t.view(-1)))
            .collect()
    }

    #[test]
    fn the_flat_buffer_is_the_variables() {
        let (vs, _) = store(0);
        let before = values(&vs);
        let mut flat = FlatParams::new(&vs);
        assert_eq!(values(&vs), before, "values unchanged by the move");
        let zero = flat.flat.zeros_like();
        let zero = FlatParams {
            vars: vec![],
            flat: zero,
        };
        flat.lerp_towards(&zero, 0.5);
        let halved: Vec<f32> = before.iter().map(|x| x * 0.5).collect();
        assert_eq!(values(&vs), halved, "the variables see the buffer's update");
    }

    #[test]
    fn adam_on_the_flat_buffer_matches_libtorchs_adam() {
        let x = Tensor::of_slice(&[0.5f32, -1.0, 2.0, 0.1, 0.3, -0.7]).view([2, 3]);
        let loss = |l: &nn::Linear| x.apply(l).square().sum(Kind::Float);
        let (reference_vs, reference) = store(3);
        let mut opt = nn::Adam::default().build(&reference_vs, 1e-2).unwrap();
        let (mut vs, layer) = store(4);
        vs.copy(&reference_vs).unwrap();
        let mut params = FlatParams::new(&vs);
        let mut adam = Adam::new(&params, 1e-2);
        for _ in 0..50 {
            opt.backward_step(&loss(&reference));
            adam.step(&mut params, &loss(&layer));
        }
        for (a, b) in values(&vs).iter().zip(values(&reference_vs)) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn restored_adam_steps_as_the_original() {
        let x = Tensor::of_slice(&[0.5f32, -1.0, 2.0]).view([1, 3]);
        let loss = |l: &nn::Linear| x.apply(l).square().sum(Kind::Float);
        let (vs, layer) = store(5);
        let mut params = FlatParams::new(&vs);
        let mut adam = Adam::new(&params, 1e-2);
        for _ in 0..5 {
            adam.step(&mut params, &loss(&layer));
        }
        let (mut twin_vs, twin_layer) = store(6);
        twin_vs.copy(&vs).unwrap();
        let mut twin_params = FlatParams::new(&twin_vs);
        let mut twin = Adam::new(&twin_params, 1e-2);
        twin.restore("a", &adam.state("a")).unwrap();
        for _ in 0..5 {
            adam.step(&mut params, &loss(&layer));
            twin.step(&mut twin_params, &loss(&twin_layer));
        }
        assert_eq!(values(&vs), values(&twin_vs), "bit for bit");
        assert!(twin.restore("b", &adam.state("a")).is_err());
    }
}

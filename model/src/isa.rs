//! The instruction sets the vector stepper is compiled for, and which of them this CPU runs.

use std::fmt;

/// One compiled copy of the vector stepper (see `Model::step_lanes_on`): all give the same
/// bits, at different speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VectorIsa {
    /// The x86-64 baseline (SSE2), or the target's own on other architectures: runs anywhere.
    Baseline,
    /// 256-bit AVX2 vectors.
    Avx2,
}

impl VectorIsa {
    /// Every copy, narrowest first.
    pub const ALL: [Self; 2] = [Self::Baseline, Self::Avx2];

    /// Whether this CPU can run the copy.
    pub fn is_supported(self) -> bool {
        match self {
            Self::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx2 => false,
        }
    }

    /// The widest copy this CPU runs: what `Model::step_lanes` uses.
    pub fn best() -> Self {
        Self::ALL
            .into_iter()
            .rev()
            .find(|isa| isa.is_supported())
            .unwrap_or(Self::Baseline)
    }

    /// The name `bench --in-process` reports (`isa` in its JSON line).
    pub fn name(self) -> &'static str {
        match self {
            Self::Baseline => "baseline",
            Self::Avx2 => "avx2",
        }
    }
}

impl fmt::Display for VectorIsa {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_copy_is_one_this_cpu_runs() {
        assert!(VectorIsa::best().is_supported() && VectorIsa::Baseline.is_supported());
        assert_eq!(VectorIsa::Avx2.to_string(), "avx2");
    }
}

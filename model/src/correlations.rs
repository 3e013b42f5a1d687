//! Material correlations: open-circuit potentials and electrolyte transport properties.
//!
//! Each property is either a built-in named correlation (the functions of
//! `shared/reference/spmet.md`) or a user table interpolated linearly and clamped at its ends.

use super::lanes::Real;
use serde::Deserialize;

/// A table of points `(x, y)` with strictly increasing `x`, interpolated linearly; beyond
/// its ends constant (the project's own tables) or extended linearly (BPX's, as PyBaMM
/// reads them).
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    x: Vec<f64>,
    y: Vec<f64>,
    /// `1 / spacing` when the points are equally spaced (tables sampled from an expression):
    /// the interval is then found by one multiplication instead of a search.
    inv_spacing: Option<f64>,
    /// Whether values beyond the ends follow the end intervals' lines.
    extrapolate: bool,
}

impl Table {
    /// Builds a table, checking lengths, finiteness and strictly increasing abscissae.
    pub fn new(x: Vec<f64>, y: Vec<f64>) -> Result<Self, String> {
        if x.len() != y.len() {
            return Err(format!(
                "table has {} abscissae but {} values",
                x.len(),
                y.len()
            ));
        }
        if x.len() < 2 {
            return Err("table needs at least two points".into());
        }
        if x.iter().chain(&y).any(|v| !v.is_finite()) {
            return Err("table holds a value that is not finite".into());
        }
        if let Some(i) = x.windows(2).position(|w| w[1] <= w[0]) {
            return Err(format!(
                "table abscissae must increase strictly; point {} ({}) follows {}",
                i + 1,
                x[i + 1],
                x[i]
            ));
        }
        Ok(Self {
            x,
            y,
            inv_spacing: None,
            extrapolate: false,
        })
    }

    /// A table of `y` at `y.len()` equally spaced points from `x0` to `x1`.
    pub fn uniform(x0: f64, x1: f64, y: Vec<f64>) -> Result<Self, String> {
        let n = y.len();
        if n < 2 || !(x0.is_finite() && x1.is_finite() && x1 > x0) {
            return Err(format!(
                "a sampled table needs two points over x0 < x1, got [{x0}, {x1}]"
            ));
        }
        let h = (x1 - x0) / (n - 1) as f64;
        let x = (0..n).map(|i| x0 + i as f64 * h).collect();
        let mut t = Self::new(x, y)?;
        t.inv_spacing = Some(1.0 / h);
        Ok(t)
    }

    /// The same table, extended linearly beyond its ends instead of held constant.
    pub fn extrapolated(mut self) -> Self {
        self.extrapolate = true;
        self
    }

    /// The abscissae.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// The values.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Whether the table extends linearly beyond its ends.
    pub fn extrapolates(&self) -> bool {
        self.extrapolate
    }

    /// Linear interpolation, constant (or linear, see [`Table::extrapolated`]) beyond the
    /// first and last points.
    pub fn eval(&self, at: f64) -> f64 {
        let n = self.x.len();
        let hi = if at <= self.x[0] {
            if !self.extrapolate {
                return self.y[0];
            }
            1
        } else if at >= self.x[n - 1] {
            if !self.extrapolate {
                return self.y[n - 1];
            }
            n - 1
        } else if let Some(inv) = self.inv_spacing {
            // Within the table: the interval from the spacing, kept inside [1, n - 1].
            (((at - self.x[0]) * inv) as usize + 1).clamp(1, n - 1)
        } else {
            self.x.partition_point(|&v| v <= at)
        };
        let (x0, x1, y0, y1) = (self.x[hi - 1], self.x[hi], self.y[hi - 1], self.y[hi]);
        y0 + (y1 - y0) * (at - x0) / (x1 - x0)
    }
}

/// A function of stoichiometry that is not an OCP: a constant or a table (entropic
/// coefficients, V/K; stoichiometry-dependent solid diffusivities, m^2/s).
#[derive(Debug, Clone, PartialEq)]
pub enum StoichiometryFunction {
    /// The same value at every stoichiometry.
    Constant(f64),
    /// A table of stoichiometry (-) against the value.
    Table(Table),
}

impl StoichiometryFunction {
    /// The value at stoichiometry `theta`.
    #[inline(always)]
    pub fn at<R: Real>(&self, theta: R) -> R {
        match self {
            Self::Constant(v) => R::splat(*v),
            Self::Table(t) => theta.map(|x| t.eval(x)),
        }
    }
}

/// Open-circuit potential of an electrode against Li/Li+, as a function of stoichiometry.
#[derive(Debug, Clone, PartialEq)]
pub enum Ocp {
    /// Graphite of the LG Chem cell: a sum of seven Gaussians.
    GraphiteLgc,
    /// NMC of the LG Chem cell: a seven-term Fourier series.
    NmcLgc,
    /// User table of stoichiometry (-) against potential (V).
    Table(Table),
}

const GRAPHITE_A: [f64; 7] = [1.237e12, 427.5, 0.03499, 0.05214, 0.04712, 0.08932, 0.02026];
const GRAPHITE_B: [f64; 7] = [-0.3552, -0.3951, 0.134, 0.1475, 0.2752, 0.6794, 0.4694];
const GRAPHITE_C: [f64; 7] = [0.07266, 0.1663, 0.04924, 0.07708, 0.1939, 1.713, 0.07461];
const NMC_A: [f64; 7] = [-3.414, -2.667, -1.629, -0.8025, -0.3005, -0.08076, -0.01273];
const NMC_B: [f64; 7] = [0.7653, 0.7529, 0.5915, 0.3694, 0.1636, 0.0495, 0.006789];
const NMC_W: f64 = 5.312;

impl Ocp {
    /// Names of the built-in OCP correlations.
    pub const NAMES: [&'static str; 2] = ["graphite-lgc", "nmc-lgc"];

    /// Looks up a built-in correlation by name.
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "graphite-lgc" => Some(Self::GraphiteLgc),
            "nmc-lgc" => Some(Self::NmcLgc),
            _ => None,
        }
    }

    /// Open-circuit potential (V) at stoichiometry `theta`.
    #[inline(always)]
    pub fn potential_v<R: Real>(&self, theta: R) -> R {
        match self {
            Self::GraphiteLgc => {
                // A loop, not an iterator: its body must inline into the vector stepper's
                // copies (a closure this size would be left out of line, built for neither).
                let mut u = R::splat(-0.0);
                for i in 0..7 {
                    let z = (theta - GRAPHITE_B[i]) / GRAPHITE_C[i];
                    u += (-z * z).exp() * GRAPHITE_A[i];
                }
                u
            }
            Self::NmcLgc => {
                // cos(k w th), sin(k w th) by the angle-addition recurrence: one sin/cos pair.
                let (s1, c1) = (theta * NMC_W).sin_cos();
                let (mut s, mut c) = (s1, c1);
                let mut u = R::splat(1.972);
                for k in 0..7 {
                    u += c * NMC_A[k] + s * NMC_B[k];
                    let next_c = c * c1 - s * s1;
                    s = s * c1 + c * s1;
                    c = next_c;
                }
                u
            }
            Self::Table(t) => theta.map(|x| t.eval(x)),
        }
    }
}

/// A transport property of the electrolyte as a function of concentration and temperature.
#[derive(Debug, Clone, PartialEq)]
pub enum ElectrolyteProperty {
    /// Valoen & Reimers (2005) LiPF6 diffusivity (m^2/s); temperature enters through Tg.
    DiffusivityValoenReimers,
    /// The LG Chem cell's conductivity fit (S/m) at the reference temperature.
    ConductivityLgcFit,
    /// Valoen & Reimers thermodynamic factor `1 + d ln f / d ln c` (-).
    ThermodynamicFactorValoenReimers,
    /// User table of concentration (mol/m^3) against the value at the reference temperature.
    Table(Table),
    /// The same value at every concentration and temperature (before any Arrhenius factor).
    Constant(f64),
}

impl ElectrolyteProperty {
    /// Looks up a built-in correlation by name for the given property kind.
    pub fn named(kind: PropertyKind, name: &str) -> Option<Self> {
        match (kind, name) {
            (PropertyKind::Diffusivity, "valoen-reimers") => Some(Self::DiffusivityValoenReimers),
            (PropertyKind::Conductivity, "lgc-fit") => Some(Self::ConductivityLgcFit),
            (PropertyKind::ThermodynamicFactor, "valoen-reimers") => {
                Some(Self::ThermodynamicFactorValoenReimers)
            }
            _ => None,
        }
    }

    /// Value at concentration `c_mol_m3` and temperature `temp_k`, before any Arrhenius factor.
    ///
    /// `t_plus` and `ref_temp_k` are needed by the thermodynamic factor only.
    #[inline(always)]
    pub fn eval<R: Real>(&self, c_mol_m3: R, temp_k: R, t_plus: f64, ref_temp_k: f64) -> R {
        let c = c_mol_m3 * 1e-3; // the fits take mol/L
        let k = R::splat;
        match self {
            Self::DiffusivityValoenReimers => {
                // log10(D / 1e-4 m^2/s) = d0 + d1 c with d0 = -2.4887 - 822.3727 / (T - Tg)
                // and d1 = 1.0369 - 407.9648 / (T - Tg): one division, and the power of ten
                // taken as e^(ln 10 log10 D).
                let tg = c * 2.8023 + 0.0094;
                let log10_d =
                    (c * 1.0369 - 2.4887 - (c * 407.9648 + 822.3727) / (temp_k - tg)) - 4.0;
                (log10_d * std::f64::consts::LN_10).exp()
            }
            Self::ConductivityLgcFit => {
                let dc = c - 1.0;
                c * 0.918 * c * (dc * -0.091 * dc - dc * 0.682).exp()
            }
            Self::ThermodynamicFactorValoenReimers => {
                (k(0.601) - c.sqrt() * 0.24
                    + (k(1.0) - (temp_k - ref_temp_k) * 0.0052) * 0.982 * c * c.sqrt())
                    / (1.0 - t_plus)
            }
            Self::Table(t) => c_mol_m3.map(|x| t.eval(x)),
            Self::Constant(v) => k(*v),
        }
    }
}

/// Which electrolyte property a correlation describes (for name look-up).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PropertyKind {
    /// Salt diffusivity, m^2/s.
    Diffusivity,
    /// Ionic conductivity, S/m.
    Conductivity,
    /// Thermodynamic factor, dimensionless.
    ThermodynamicFactor,
}

impl PropertyKind {
    /// The built-in names valid for this kind.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            Self::Diffusivity => &["valoen-reimers"],
            Self::Conductivity => &["lgc-fit"],
            Self::ThermodynamicFactor => &["valoen-reimers"],
        }
    }
}

/// How a correlation is written in a parameter file: a built-in name or a table.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum CorrelationSpec {
    /// A constant (electrolyte properties only).
    Constant(f64),
    /// A built-in correlation's name.
    Named(String),
    /// An OCP table.
    OcpTable {
        /// Stoichiometry, strictly increasing.
        stoichiometry: Vec<f64>,
        /// Potential against Li/Li+, V.
        potential_v: Vec<f64>,
    },
    /// A table of another function of stoichiometry (entropic coefficient, diffusivity).
    StoichiometryTable {
        /// Stoichiometry, strictly increasing.
        stoichiometry: Vec<f64>,
        /// The value, in the field's unit.
        value: Vec<f64>,
    },
    /// An electrolyte property table.
    PropertyTable {
        /// Concentration, mol/m^3, strictly increasing.
        concentration_mol_m3: Vec<f64>,
        /// The property at the reference temperature, in its SI unit.
        value: Vec<f64>,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_interpolates_and_clamps() {
        let t = Table::new(vec![0.0, 1.0, 3.0], vec![0.0, 2.0, 6.0]).unwrap();
        assert_eq!(t.eval(-1.0), 0.0);
        assert_eq!(t.eval(0.5), 1.0);
        assert_eq!(t.eval(2.0), 4.0);
        assert_eq!(t.eval(9.0), 6.0);
    }

    #[test]
    fn table_rejects_unsorted_points() {
        let err = Table::new(vec![0.0, 0.0], vec![1.0, 2.0]).unwrap_err();
        assert!(err.contains("increase strictly"), "{err}");
    }

    #[test]
    fn fourier_recurrence_matches_direct_sum() {
        // The recurrence is an optimisation of the formula in spmet.md; check it against it.
        for &th in &[0.2, 0.45, 0.9] {
            let direct: f64 = 1.972
                + (0..7)
                    .map(|k| {
                        let a = (k + 1) as f64 * NMC_W * th;
                        NMC_A[k] * a.cos() + NMC_B[k] * a.sin()
                    })
                    .sum::<f64>();
            assert!((Ocp::NmcLgc.potential_v(th) - direct).abs() < 1e-12);
        }
    }
}

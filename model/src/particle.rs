//! Solid diffusion in a spherical particle: finite differences in space, exact in time in
//! the operator's modal coordinates (the method: docs/model.md, "Time stepping").

use super::electrolyte::sum;
use super::lanes::Real;
use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// Spectral form of the discretised diffusion operator of one particle.
#[derive(Debug, Clone)]
pub struct ParticleOperator {
    /// Node spacing, m.
    pub spacing_m: f64,
    /// Eigenvalues of the dimensionless operator `A0` (<= 0, mode 0 is exactly 0).
    lambda: Vec<f64>,
    /// Modal forcing per unit pore-wall flux, (mol/m^3/s) / (mol/m^2/s).
    forcing: Vec<f64>,
    /// `forcing / lambda` of modes 1.. (mode 0, whose eigenvalue is 0, has none), m^-1.
    forcing_per_lambda: Vec<f64>,
    /// Row that maps modes to the surface concentration (flux term excluded).
    surface_row: Vec<f64>,
    /// Modes -> interior nodal concentrations.
    to_nodes: DMatrix<f64>,
    /// Interior nodal concentrations -> modes.
    to_modes: DMatrix<f64>,
}

impl ParticleOperator {
    /// Builds the operator for a particle of `radius_m` split into `intervals` (>= 4).
    pub fn new(radius_m: f64, intervals: usize) -> Self {
        assert!(
            intervals >= 4,
            "a particle needs at least 4 radial intervals"
        );
        let n = intervals - 1; // interior nodes r_i = i h, i = 1..=n
        let h = radius_m / intervals as f64;
        // Row i (node i+1): (1 - 1/k) c_{k-1} - 2 c_k + (1 + 1/k) c_{k+1}, k = i + 1.
        let mut sub = vec![0.0; n - 1]; // A0[i+1][i]
        let mut sup = vec![0.0; n - 1]; // A0[i][i+1]
        let mut diag = vec![-2.0; n];
        for i in 0..n {
            let k = (i + 1) as f64;
            if i + 1 < n {
                sup[i] = 1.0 + 1.0 / k;
            }
            if i > 0 {
                sub[i - 1] = 1.0 - 1.0 / k;
            }
        }
        // Centre: c_0 = (4 c_1 - c_2) / 3 enters row 0 with weight (1 - 1/1) = 0: nothing to do.
        // Surface: c_N = (4 c_{N-1} - c_{N-2}) / 3 - 2 h j / (3 D), weight (1 + 1/n) in row n-1.
        let w = 1.0 + 1.0 / n as f64;
        diag[n - 1] += w * 4.0 / 3.0;
        sub[n - 2] -= w / 3.0;
        let mut b = vec![0.0; n];
        // (D/h^2) * w * (-2 h j / (3 D)) = -(2 w / (3 h)) j: independent of D.
        b[n - 1] = -2.0 * w / (3.0 * h);

        // Diagonal similarity S making S A0 S^-1 symmetric.
        let mut s = vec![1.0; n];
        for i in 0..n - 1 {
            s[i + 1] = s[i] * (sup[i] / sub[i]).sqrt();
        }
        let mut sym = DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            sym[(i, i)] = diag[i];
            if i + 1 < n {
                let off = (sup[i] * sub[i]).sqrt();
                sym[(i, i + 1)] = off;
                sym[(i + 1, i)] = off;
            }
        }
        let eig = SymmetricEigen::new(sym);
        // Order modes by decay rate, the null mode first.
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut lambda = Vec::with_capacity(n);
        let mut to_nodes = DMatrix::<f64>::zeros(n, n);
        for (m, &k) in order.iter().enumerate() {
            lambda.push(eig.eigenvalues[k]);
            for i in 0..n {
                to_nodes[(i, m)] = eig.eigenvectors[(i, k)] / s[i];
            }
        }
        lambda[0] = 0.0; // the uniform profile is an exact null vector
                         // Scale the null mode's column to all ones, so z_0 is the bulk concentration.
        let scale = to_nodes[(0, 0)];
        for i in 0..n {
            to_nodes[(i, 0)] /= scale;
        }
        let to_modes = to_nodes
            .clone()
            .try_inverse()
            .expect("eigenvector basis is invertible");
        let forcing: Vec<f64> = (&to_modes * DVector::from_vec(b)).iter().copied().collect();
        let forcing_per_lambda = forcing[1..]
            .iter()
            .zip(&lambda[1..])
            .map(|(g, l)| g / l)
            .collect();
        let surface_row = (0..n)
            .map(|m| (4.0 * to_nodes[(n - 1, m)] - to_nodes[(n - 2, m)]) / 3.0)
            .collect();
        Self {
            spacing_m: h,
            lambda,
            forcing,
            forcing_per_lambda,
            surface_row,
            to_nodes,
            to_modes,
        }
    }

    /// Number of states (interior nodes).
    pub fn len(&self) -> usize {
        self.lambda.len()
    }

    /// Always false: a particle has at least three states.
    pub fn is_empty(&self) -> bool {
        self.lambda.is_empty()
    }

    /// Modal state of a uniform profile at `c_mol_m3`.
    pub fn uniform(&self, c_mol_m3: f64, modes: &mut [f64]) {
        modes.fill(0.0);
        modes[0] = c_mol_m3;
    }

    /// Advances the modes exactly over `dt_s` at diffusivity `d_m2_s` and flux `j_mol_m2_s`.
    ///
    /// Mode k (rate `mu = D lambda / h^2`) moves by `(e^(mu dt) - 1) (z + g j / mu)`: one
    /// `exp_m1` and no division per mode, since `g / mu = (g / lambda) (h^2 / D)`.
    #[inline(always)]
    pub fn advance<R: Real>(&self, modes: &mut [R], d_m2_s: R, j_mol_m2_s: R, dt_s: f64) {
        let h2 = self.spacing_m * self.spacing_m;
        let rate_dt = d_m2_s * (dt_s / h2);
        let j_per_rate = j_mol_m2_s * h2 / d_m2_s;
        modes[0] += j_mol_m2_s * self.forcing[0] * dt_s;
        let rest = modes[1..]
            .iter_mut()
            .zip(&self.lambda[1..])
            .zip(&self.forcing_per_lambda);
        for ((z, &lambda), &g_per_lambda) in rest {
            let em1 = (rate_dt * lambda).exp_m1();
            *z += em1 * (*z + j_per_rate * g_per_lambda);
        }
    }

    /// Bulk (volume-average) concentration, mol/m^3.
    #[inline(always)]
    pub fn bulk<R: Real>(&self, modes: &[R]) -> R {
        modes[0]
    }

    /// The surface concentration's share carried by the modes (the flux term excluded).
    #[inline(always)]
    pub fn surface_of_modes<R: Real>(&self, modes: &[R]) -> R {
        sum(self.surface_row.iter().zip(modes).map(|(&a, &z)| z * a))
    }

    /// Surface concentration from [`Self::surface_of_modes`] at diffusivity `d_m2_s` and
    /// flux `j_mol_m2_s`, mol/m^3.
    #[inline(always)]
    pub fn surface<R: Real>(&self, of_modes: R, d_m2_s: R, j_mol_m2_s: R) -> R {
        of_modes - j_mol_m2_s * (2.0 * self.spacing_m) / (d_m2_s * 3.0)
    }

    /// Interior nodal concentrations from modes, mol/m^3.
    pub fn nodes(&self, modes: &[f64], out: &mut [f64]) {
        let c = &self.to_nodes * DVector::from_column_slice(modes);
        out.copy_from_slice(c.as_slice());
    }

    /// Modes from interior nodal concentrations.
    pub fn modes_from_nodes(&self, nodes: &[f64], out: &mut [f64]) {
        let z = &self.to_modes * DVector::from_column_slice(nodes);
        out.copy_from_slice(z.as_slice());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bulk_rate_is_exact_coulomb_counting() {
        // d(bulk)/dt = -3 j / R for the continuous sphere; the scheme reproduces it exactly.
        let r = 4.75e-6;
        let op = ParticleOperator::new(r, 20);
        assert!(
            (op.forcing[0] - (-3.0 / r)).abs() < 1e-9 * 3.0 / r,
            "{}",
            op.forcing[0]
        );
    }

    #[test]
    fn modes_round_trip_and_decay() {
        let op = ParticleOperator::new(8.75e-6, 20);
        let nodes: Vec<f64> = (0..op.len()).map(|i| 20000.0 + 100.0 * i as f64).collect();
        let mut z = vec![0.0; op.len()];
        op.modes_from_nodes(&nodes, &mut z);
        let mut back = vec![0.0; op.len()];
        op.nodes(&z, &mut back);
        for (a, b) in nodes.iter().zip(&back) {
            assert!((a - b).abs() < 1e-8, "{a} vs {b}");
        }
        assert!(op.lambda[1..].iter().all(|&l| l < 0.0));
        // At rest a non-uniform profile relaxes to its own bulk value.
        let bulk = op.bulk(&z);
        op.advance(&mut z, 2.24e-14, 0.0, 1e5);
        op.nodes(&z, &mut back);
        assert!(back.iter().all(|c| (c - bulk).abs() < 1e-6));
    }
}

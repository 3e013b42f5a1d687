//! Electrolyte diffusion across anode | separator | cathode.
//!
//! Finite differences on a node grid per region (`nx = [n_anode, n_sep, n_cathode]`
//! intervals). The boundary nodes (both current collectors, both interfaces) are not states:
//! they follow from zero flux at the collectors and continuity of concentration and flux at
//! the interfaces, each written with second-order one-sided differences. Diffusion is in flux
//! form `d/dx (D_eff dc/dx)` with the effective diffusivity at a face the mean of its two
//! nodes; a sub-step is linearly implicit (`D` frozen at its start) and solved as banded systems (see [`ElectrolyteOperator::implicit_step`]).

use super::lanes::Real;

/// Most off-diagonals a row reaches after eliminating the boundary nodes.
const BAND: usize = 2;
const WIDTH: usize = 2 * BAND + 1;

/// A boundary node as a weighted sum of interior nodes `(interior index, weight)`.
type Elimination = [(usize, f64); 4];

/// Which region a node belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Region {
    /// Negative electrode.
    Anode = 0,
    /// Separator.
    Separator = 1,
    /// Positive electrode.
    Cathode = 2,
}

/// The discretised electrolyte: grid, boundary eliminations and the implicit stepper.
#[derive(Debug, Clone)]
pub struct ElectrolyteOperator {
    /// Intervals per region.
    pub intervals: [usize; 3],
    /// Node spacing per region, m.
    pub spacing_m: [f64; 3],
    /// Electrolyte volume fraction per region.
    pub porosity: [f64; 3],
    /// `eps^brug` per region (the Bruggeman factor on transport).
    pub bruggeman_factor: [f64; 3],
    /// Full-grid index of each boundary node: x = 0, anode|sep, sep|cathode, x = L.
    boundary_nodes: [usize; 4],
    eliminations: [Elimination; 4],
    /// Region of each full-grid node (an interface node is listed with its left region).
    node_region: Vec<Region>,
    /// Full-grid index -> interior index (usize::MAX for boundary nodes).
    interior_of: Vec<usize>,
    /// Region of each interior node.
    row_region: Vec<Region>,
    /// Per interior row: where its two face fluxes land in the band, boundaries eliminated.
    stencil: Vec<RowStencil>,
    /// Pore volume per plate area that each interior node carries, m.
    salt_weights: Vec<f64>,
    /// Groups of faces (index f = between full nodes f and f+1) that share one diffusivity.
    face_groups: [std::ops::Range<usize>; 4],
}

/// How one interior row of `K` depends on its two face diffusivities.
#[derive(Debug, Clone)]
struct RowStencil {
    /// Full-grid index of the row's node.
    full: usize,
    /// `eps^brug / (eps h^2)` of the row's region.
    scale: f64,
    /// Band offsets (column - row + BAND) and weights multiplying the left face's D.
    left: Vec<(usize, f64)>,
    /// The same for the right face.
    right: Vec<(usize, f64)>,
}

impl ElectrolyteOperator {
    /// Builds the operator; each region needs at least 4 intervals (face groups stay apart).
    pub fn new(
        intervals: [usize; 3],
        thickness_m: [f64; 3],
        porosity: [f64; 3],
        brug: [f64; 3],
    ) -> Self {
        assert!(
            intervals.iter().all(|&n| n >= 3),
            "each electrolyte region needs >= 3 intervals"
        );
        let spacing_m = [0, 1, 2].map(|r| thickness_m[r] / intervals[r] as f64);
        let bruggeman_factor = [0, 1, 2].map(|r| porosity[r].powf(brug[r]));
        let total = intervals.iter().sum::<usize>();
        let boundary_nodes = [0, intervals[0], intervals[0] + intervals[1], total];
        let mut interior_of = vec![usize::MAX; total + 1];
        let mut node_region = Vec::with_capacity(total + 1);
        let mut next = 0;
        for (i, slot) in interior_of.iter_mut().enumerate() {
            node_region.push(if i <= boundary_nodes[1] {
                Region::Anode
            } else if i <= boundary_nodes[2] {
                Region::Separator
            } else {
                Region::Cathode
            });
            if !boundary_nodes.contains(&i) {
                *slot = next;
                next += 1;
            }
        }
        let row_region = (0..=total)
            .filter(|i| !boundary_nodes.contains(i))
            .map(|i| node_region[i])
            .collect();
        let idx = |full: usize| interior_of[full];
        let (b1, b2, last) = (boundary_nodes[1], boundary_nodes[2], total);
        // Interface: beta_L (3c_I - 4c_{I-1} + c_{I-2}) = beta_R (-3c_I + 4c_{I+1} - c_{I+2}).
        let interface = |i: usize, left: usize, right: usize| -> Elimination {
            let bl = bruggeman_factor[left] / spacing_m[left];
            let br = bruggeman_factor[right] / spacing_m[right];
            let den = 3.0 * (bl + br);
            [
                (idx(i - 1), 4.0 * bl / den),
                (idx(i - 2), -bl / den),
                (idx(i + 1), 4.0 * br / den),
                (idx(i + 2), -br / den),
            ]
        };
        let eliminations = [
            [
                (idx(1), 4.0 / 3.0),
                (idx(2), -1.0 / 3.0),
                (0, 0.0),
                (0, 0.0),
            ],
            interface(b1, 0, 1),
            interface(b2, 1, 2),
            [
                (idx(last - 1), 4.0 / 3.0),
                (idx(last - 2), -1.0 / 3.0),
                (0, 0.0),
                (0, 0.0),
            ],
        ];
        let mut op = Self {
            intervals,
            spacing_m,
            porosity,
            bruggeman_factor,
            boundary_nodes,
            eliminations,
            node_region,
            interior_of,
            row_region,
            stencil: Vec::new(),
            salt_weights: Vec::new(),
            face_groups: [0..2, b1 - 2..b1 + 2, b2 - 2..b2 + 2, last - 2..last],
        };
        op.stencil = op.build_stencil();
        op.salt_weights = (1..last)
            .filter(|i| !boundary_nodes.contains(i))
            .map(|i| {
                let r = op.node_region[i] as usize;
                let next_to_boundary =
                    boundary_nodes.contains(&(i - 1)) || boundary_nodes.contains(&(i + 1));
                op.porosity[r] * op.spacing_m[r] * if next_to_boundary { 1.5 } else { 1.0 }
            })
            .collect();
        op
    }

    fn build_stencil(&self) -> Vec<RowStencil> {
        let mut rows = Vec::with_capacity(self.len());
        for full in 1..self.full_len() - 1 {
            let row = self.interior_of[full];
            if row == usize::MAX {
                continue;
            }
            let r = self.node_region[full] as usize;
            let h = self.spacing_m[r];
            // A face flux D (c_nb - c_row): +1 on the neighbour (or its elimination), -1 on the row.
            let face = |nb: usize| {
                let mut cols = vec![(BAND, -1.0)];
                let k = self.interior_of[nb];
                if k != usize::MAX {
                    cols.push((BAND + k - row, 1.0));
                } else {
                    let b = self
                        .boundary_nodes
                        .iter()
                        .position(|&x| x == nb)
                        .unwrap_or(0);
                    cols.extend(
                        self.eliminations[b]
                            .iter()
                            .filter(|e| e.1 != 0.0)
                            .map(|&(c, w)| (BAND + c - row, w)),
                    );
                }
                cols
            };
            rows.push(RowStencil {
                full,
                scale: self.bruggeman_factor[r] / (self.porosity[r] * h * h),
                left: face(full - 1),
                right: face(full + 1),
            });
        }
        rows
    }

    /// Number of states (interior nodes).
    pub fn len(&self) -> usize {
        self.node_region.len() - 4
    }

    /// Always false: the grid has interior nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of nodes of the full grid, boundaries included.
    pub fn full_len(&self) -> usize {
        self.node_region.len()
    }

    /// The four boundary concentrations: x = 0, anode|sep, sep|cathode, x = L.
    #[inline(always)]
    pub fn boundary_values<R: Real>(&self, interior: &[R]) -> [R; 4] {
        let mut values = [R::splat(0.0); 4];
        for (v, e) in values.iter_mut().zip(&self.eliminations) {
            *v = sum(e.iter().map(|&(i, w)| interior[i] * w));
        }
        values
    }

    /// Fills `full` (length `full_len`) with every node's concentration; returns the four
    /// boundary values among them (see [`Self::boundary_values`]).
    #[inline(always)]
    pub fn full_profile<R: Real>(&self, interior: &[R], full: &mut [R]) -> [R; 4] {
        let b = self.boundary_values(interior);
        for (i, slot) in full.iter_mut().enumerate() {
            let k = self.interior_of[i];
            *slot = if k == usize::MAX {
                b[self
                    .boundary_nodes
                    .iter()
                    .position(|&n| n == i)
                    .unwrap_or(0)]
            } else {
                interior[k]
            };
        }
        b
    }

    /// Trapezoidal average concentration of each region, from the full profile.
    #[inline(always)]
    pub fn region_averages<R: Real>(&self, full: &[R]) -> [R; 3] {
        let mut averages = [R::splat(0.0); 3];
        for (r, avg) in averages.iter_mut().enumerate() {
            let (a, b) = (self.boundary_nodes[r], self.boundary_nodes[r + 1]);
            let inner = sum(full[a + 1..b].iter().copied());
            *avg = (inner + (full[a] + full[b]) * 0.5) / (b - a) as f64;
        }
        averages
    }

    /// Trapezoidal average of `f(c)` over region `r` (0 anode, 1 separator, 2 cathode), from
    /// the full profile: the average [`Self::region_averages`] takes of `c` itself.
    #[inline(always)]
    pub fn region_average_of<R: Real>(&self, full: &[R], r: usize, f: impl Fn(R) -> R) -> R {
        let (a, b) = (self.boundary_nodes[r], self.boundary_nodes[r + 1]);
        let mut inner = R::splat(-0.0);
        for &c in &full[a + 1..b] {
            inner += f(c);
        }
        (inner + (f(full[a]) + f(full[b])) * 0.5) / (b - a) as f64
    }

    /// Salt per unit plate area, mol/m^2: `sum w_i c_i`, the inventory the scheme conserves.
    ///
    /// `w_i` is the pore volume node `i` stands for: `eps h`, and `1.5 eps h` next to a
    /// boundary node, whose one-sided closure hands the node half of its neighbour's cell.
    /// With the face diffusivities tied as in [`Self::implicit_step`] this sum changes only by
    /// the reaction sources, which cancel between the electrodes: it is constant to round-off.
    pub fn salt_per_area(&self, interior: &[f64]) -> f64 {
        interior
            .iter()
            .zip(&self.salt_weights)
            .map(|(w, c)| w * c)
            .sum()
    }

    /// One TR-BDF2 sub-step of `dt_s` with the diffusivity frozen at its start.
    ///
    /// TR-BDF2 (trapezoid to `gamma dt`, then BDF2) is second order and L-stable; with
    /// `gamma = 2 - sqrt 2` both stages share the matrix `I - d K`, factored once.
    /// `diffusivity_m2_s` holds the salt diffusivity at every full-grid node (overwritten
    /// with face values); `source` is
    /// `(1 - t+) a j` per region; `work` is scratch of at least `len() * 7` values.
    #[inline(always)]
    pub fn implicit_step<R: Real>(
        &self,
        interior: &mut [R],
        diffusivity_m2_s: &mut [R],
        source: [R; 3],
        dt_s: f64,
        work: &mut [R],
    ) {
        let n = self.len();
        let (band, rest) = work.split_at_mut(n * WIDTH);
        let (stage, old) = rest.split_at_mut(n);
        let old = &mut old[..n];
        self.assemble(diffusivity_m2_s, band);
        let gamma = 2.0 - std::f64::consts::SQRT_2;
        let d = 0.5 * gamma * dt_s;
        // Stage 1 right-hand side: c + d K c + gamma dt s.
        old.copy_from_slice(&interior[..n]);
        for row in 0..n {
            let kc = sum((row.saturating_sub(BAND)..(row + BAND + 1).min(n))
                .map(|col| band[row * WIDTH + BAND + col - row] * old[col]));
            stage[row] = old[row] + kc * d + self.source_at(row, source) * (gamma * dt_s);
        }
        // Turn K into I - d K and factor it.
        for v in band.iter_mut() {
            *v *= R::splat(-d);
        }
        for row in 0..n {
            band[row * WIDTH + BAND] += R::splat(1.0);
        }
        factor_banded(band, n);
        solve_factored(band, stage, n);
        let a = 1.0 / (gamma * (2.0 - gamma));
        let b = (1.0 - gamma) * (1.0 - gamma) / (gamma * (2.0 - gamma));
        for row in 0..n {
            interior[row] = stage[row] * a - old[row] * b + self.source_at(row, source) * d;
        }
        solve_factored(band, interior, n);
    }

    #[inline(always)]
    fn source_at<R: Real>(&self, row: usize, source: [R; 3]) -> R {
        let r = self.row_region[row] as usize;
        source[r] / self.porosity[r]
    }

    /// Writes the operator `K` (dc/dt = K c + s/eps) in band form, boundaries eliminated.
    ///
    /// Overwrites `diffusivity_m2_s` (node values) with face values: face `f` lies between
    /// nodes `f` and `f + 1` and takes their mean, except that the faces around each boundary
    /// node share their group's mean. The one-sided closures balance the fluxes of such a
    /// group only when its faces carry one diffusivity; with independent values the scheme
    /// leaked 9 % of the salt over a 1C charge, in which D varies twofold across the cell.
    #[inline(always)]
    fn assemble<R: Real>(&self, diffusivity_m2_s: &mut [R], band: &mut [R]) {
        let faces = self.full_len() - 1;
        for f in 0..faces {
            diffusivity_m2_s[f] = (diffusivity_m2_s[f] + diffusivity_m2_s[f + 1]) * 0.5;
        }
        for group in &self.face_groups {
            let mean = sum(diffusivity_m2_s[group.clone()].iter().copied()) / group.len() as f64;
            diffusivity_m2_s[group.clone()].fill(mean);
        }
        band.fill(R::splat(0.0));
        for (st, out) in self.stencil.iter().zip(band.chunks_exact_mut(WIDTH)) {
            let d_left = diffusivity_m2_s[st.full - 1] * st.scale;
            let d_right = diffusivity_m2_s[st.full] * st.scale;
            for &(off, w) in &st.left {
                out[off] += d_left * w;
            }
            for &(off, w) in &st.right {
                out[off] += d_right * w;
            }
        }
    }
}

/// The sum of `terms` in order, from -0.0 as `Iterator::sum` adds `f64`s (bit for bit).
#[inline(always)]
pub(crate) fn sum<R: Real>(terms: impl Iterator<Item = R>) -> R {
    terms.fold(R::splat(-0.0), |acc, t| acc + t)
}

/// LU-factors a banded matrix in place (no pivoting: `I - d K` is diagonally dominant).
///
/// The diagonal keeps the reciprocal of each pivot, so that the factorisation divides once a
/// row and [`solve_factored`] not at all.
#[inline(always)]
fn factor_banded<R: Real>(band: &mut [R], n: usize) {
    let a = |r: usize, c: usize| r * WIDTH + BAND + c - r;
    for k in 0..n {
        let inv_pivot = R::splat(1.0) / band[a(k, k)];
        band[a(k, k)] = inv_pivot;
        for r in k + 1..(k + BAND + 1).min(n) {
            let f = band[a(r, k)] * inv_pivot;
            band[a(r, k)] = f;
            for c in k + 1..(k + BAND + 1).min(n) {
                let u = band[a(k, c)];
                band[a(r, c)] -= f * u;
            }
        }
    }
}

/// Solves with a matrix factored by [`factor_banded`], in place.
#[inline(always)]
fn solve_factored<R: Real>(band: &[R], rhs: &mut [R], n: usize) {
    let a = |r: usize, c: usize| r * WIDTH + BAND + c - r;
    for r in 0..n {
        let mut s = rhs[r];
        for c in r.saturating_sub(BAND)..r {
            s -= band[a(r, c)] * rhs[c];
        }
        rhs[r] = s;
    }
    for k in (0..n).rev() {
        let mut s = rhs[k];
        for c in k + 1..(k + BAND + 1).min(n) {
            s -= band[a(k, c)] * rhs[c];
        }
        rhs[k] = s * band[a(k, k)];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> ElectrolyteOperator {
        ElectrolyteOperator::new(
            [10, 5, 10],
            [84.0e-6, 15.4e-6, 77.5e-6],
            [0.24, 0.41, 0.23],
            [1.8; 3],
        )
    }

    #[test]
    fn has_22_states_and_linear_profiles_are_reproduced() {
        let g = grid();
        assert_eq!(g.len(), 22);
        let c = vec![1000.0; 22];
        assert_eq!(
            g.boundary_values(&c).map(|v| (v * 1e6).round() / 1e6),
            [1000.0; 4]
        );
    }

    #[test]
    fn salt_weights_sum_to_the_pore_volume() {
        let g = grid();
        let total: f64 = g.salt_per_area(&[1.0; 22]);
        let pore = 0.24 * 84.0e-6 + 0.41 * 15.4e-6 + 0.23 * 77.5e-6;
        assert!((total - pore).abs() < 1e-12 * pore);
    }

    #[test]
    fn salt_is_conserved_with_a_varying_diffusivity() {
        // Opposite sources in the electrodes and a diffusivity that varies node to node: the
        // inventory must not move beyond round-off (the untied scheme moved it by 1e-3 here).
        let g = grid();
        let mut c: Vec<f64> = (0..22).map(|i| 600.0 + 50.0 * i as f64).collect();
        let before = g.salt_per_area(&c);
        let mut work = vec![0.0; 22 * 7];
        for step in 0..200 {
            let mut d: Vec<f64> = (0..g.full_len())
                .map(|i| 1e-10 * (1.0 + ((i * 7 + step) % 5) as f64))
                .collect();
            g.implicit_step(
                &mut c,
                &mut d,
                [0.05, 0.0, -0.05 * 84.0 / 77.5],
                5.0,
                &mut work,
            );
        }
        assert!(((g.salt_per_area(&c) - before) / before).abs() < 1e-12);
    }

    #[test]
    fn uniform_profile_stays_uniform_without_source() {
        let g = grid();
        let mut c = vec![1000.0; 22];
        let mut d = vec![3e-10; g.full_len()];
        let mut work = vec![0.0; 22 * 7];
        g.implicit_step(&mut c, &mut d, [0.0; 3], 10.0, &mut work);
        assert!(c.iter().all(|v| (v - 1000.0).abs() < 1e-9));
    }

    #[test]
    fn banded_solver_solves_a_known_system() {
        // A pentadiagonal system with a known solution x = 1..n.
        let n = 6;
        let mut band = vec![0.0; n * WIDTH];
        let x: Vec<f64> = (1..=n).map(|v| v as f64).collect();
        let mut rhs = vec![0.0; n];
        for r in 0..n {
            for c in r.saturating_sub(2)..(r + 3).min(n) {
                let v = if r == c {
                    6.0
                } else {
                    -1.0 / (1 + r + c) as f64
                };
                band[r * WIDTH + BAND + c - r] = v;
                rhs[r] += v * x[c];
            }
        }
        factor_banded(&mut band, n);
        solve_factored(&band, &mut rhs, n);
        for (a, b) in rhs.iter().zip(&x) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}

//! The onset of a current: the particle's surface concentration after a step from rest,
//! against the series solution of spherical diffusion with a constant flux (Crank, "The
//! Mathematics of Diffusion", eq. 6.60), grid by grid. The finite-difference closure at the
//! surface carries the flux straight through (a jump of 2 h j / 3 D at t = 0+), where the
//! exact surface value starts from rest and moves as sqrt(t): that jump shrinks as the
//! interval h does, which is why the PyBaMM form runs on 40 radial intervals (docs/fidelity.md).

use battery_model::particle::ParticleOperator;

/// The nmc-pouch anode particle at 1C: radius, diffusivity and pore-wall flux.
const RADIUS_M: f64 = 4.75e-6;
const D_M2_S: f64 = 3.5e-14;
/// Pore-wall molar flux out of the particle at 1C (61.956 A over a_n L_n A F), mol/(m^2 s).
const FLUX_MOL_M2_S: f64 = 1.2e-5;

/// The first `n` positive roots of tan(l) = l, each in (k pi, k pi + pi/2).
fn roots(n: usize) -> Vec<f64> {
    (1..=n)
        .map(|k| {
            let pi = std::f64::consts::PI;
            let mut l = k as f64 * pi + pi / 2.0 - 1e-3;
            for _ in 0..60 {
                let f = l.tan() - l;
                let df = 1.0 / l.cos().powi(2) - 1.0;
                l -= f / df;
            }
            l
        })
        .collect()
}

/// The exact surface concentration change at `t_s` after the flux starts, mol/m^3.
fn exact_surface_change(t_s: f64, roots: &[f64]) -> f64 {
    let tau = D_M2_S * t_s / (RADIUS_M * RADIUS_M);
    let tail: f64 = roots.iter().map(|l| (-l * l * tau).exp() / (l * l)).sum();
    -(FLUX_MOL_M2_S * RADIUS_M / D_M2_S) * (3.0 * tau + 0.2 - 2.0 * tail)
}

/// The discrete surface concentration change at each of `times_s` on `intervals`.
fn discrete_surface_change(intervals: usize, times_s: &[f64]) -> Vec<f64> {
    let op = ParticleOperator::new(RADIUS_M, intervals);
    let mut modes = vec![0.0; op.len()];
    let c0 = 20_000.0;
    op.uniform(c0, &mut modes);
    let mut t = 0.0;
    times_s
        .iter()
        .map(|&until| {
            op.advance(&mut modes, D_M2_S, FLUX_MOL_M2_S, until - t);
            t = until;
            op.surface(op.surface_of_modes(&modes), D_M2_S, FLUX_MOL_M2_S) - c0
        })
        .collect()
}

#[test]
fn the_surface_jump_at_onset_shrinks_with_the_radial_interval() {
    let roots = roots(4000);
    let times_s = [0.001, 0.1, 1.0, 10.0, 100.0, 1000.0];
    let scale = FLUX_MOL_M2_S * RADIUS_M / D_M2_S;
    let mut errors = Vec::new();
    for intervals in [20, 40, 80, 160] {
        let discrete = discrete_surface_change(intervals, &times_s);
        let rel: Vec<f64> = discrete
            .iter()
            .zip(&times_s)
            .map(|(d, &t)| (d - exact_surface_change(t, &roots)) / scale)
            .collect();
        eprintln!("intervals {intervals:>3}: error / (j R / D) at {times_s:?} s = {rel:.5?}");
        errors.push(rel);
    }
    // At once the closure carries the flux: -2 h j / (3 D) = -(2 / 3N) (j R / D) against an
    // exact change of ~0, to 2 % of that (at 1 ms the exact change is 0.4 % of j R / D).
    for (k, n) in [20.0, 40.0, 80.0, 160.0].iter().enumerate() {
        let jump = -2.0 / (3.0 * n);
        assert!(
            (errors[k][0] - jump).abs() < 0.02 * jump.abs() + 5e-3,
            "{n}: {}",
            errors[k][0]
        );
    }
    // Each doubling of the intervals halves the error at onset (first order in h: the
    // jump) and quarters it once the boundary layer has grown (second order, the scheme's
    // own), where on the paper's 20 intervals it is 0.2 % of j R / D (about 0.05 mV here).
    for k in 0..3 {
        let onset = errors[k + 1][0] / errors[k][0];
        assert!((0.4..0.55).contains(&onset), "onset ratio {onset}");
        let late = errors[k + 1][5] / errors[k][5];
        assert!((0.2..0.3).contains(&late), "late ratio {late}");
    }
    assert!(errors[0][5].abs() < 3e-3 && errors[1][5].abs() < 1e-3);
}

//! Heat conduction between neighbouring cells of a series string (tabs, busbars, contact).

/// Exchanges heat between neighbours in a row of cells over `dt_s`: `conductance_w_per_k`
/// between cell k and k + 1, every cell of heat capacity `heat_capacity_j_per_k`.
///
/// Backward Euler on the row's conduction: `(C I + dt G L) T' = C T`, with `L` the Laplacian
/// of the row. The matrix is an M-matrix whose inverse has rows summing to one, so every
/// new temperature is a convex combination of the old ones (no overshoot at any step size),
/// and its columns sum to zero, so the heat `sum C T` is kept (to round-off). A zero
/// conductance leaves the temperatures untouched.
pub fn exchange_heat(
    temps_k: &mut [f64],
    conductance_w_per_k: f64,
    heat_capacity_j_per_k: f64,
    dt_s: f64,
) {
    let n = temps_k.len();
    if n < 2 || conductance_w_per_k == 0.0 {
        return;
    }
    let a = conductance_w_per_k * dt_s / heat_capacity_j_per_k;
    // Thomas algorithm on the tridiagonal system: diagonal 1 + a (ends) or 1 + 2a, off -a.
    let diag = |k: usize| 1.0 + if k == 0 || k == n - 1 { a } else { 2.0 * a };
    let mut upper = vec![0.0; n];
    upper[0] = -a / diag(0);
    temps_k[0] /= diag(0);
    for k in 1..n {
        let pivot = diag(k) + a * upper[k - 1];
        upper[k] = -a / pivot;
        temps_k[k] = (temps_k[k] + a * temps_k[k - 1]) / pivot;
    }
    for k in (0..n - 1).rev() {
        temps_k[k] -= upper[k] * temps_k[k + 1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_is_kept_and_temperatures_stay_within_their_range() {
        let before = [300.0, 310.0, 305.0, 298.0, 320.0];
        for g in [0.1, 2.0, 1e4] {
            let mut t = before;
            exchange_heat(&mut t, g, 846.5, 60.0);
            let (sum0, sum1): (f64, f64) = (before.iter().sum(), t.iter().sum());
            // Round-off of a 5-term Thomas solve on values near 300: a few ulps of the sum.
            assert!(
                (sum1 - sum0).abs() < 1e-11 * sum0,
                "g {g}: {sum0} -> {sum1}"
            );
            assert!(t.iter().all(|&x| (298.0..=320.0).contains(&x)), "{t:?}");
            let spread = |v: &[f64]| {
                v.iter().fold(f64::MIN, |a, &b| a.max(b))
                    - v.iter().fold(f64::MAX, |a, &b| a.min(b))
            };
            assert!(spread(&t) < spread(&before));
        }
        let mut t = before;
        exchange_heat(&mut t, 0.0, 846.5, 60.0);
        assert_eq!(t, before, "zero conductance: untouched, bit for bit");
    }

    #[test]
    fn two_cells_relax_towards_each_other_as_backward_euler_says() {
        // d(T1 - T0)/dt = -2 g / C (T1 - T0): one implicit step divides the gap by 1 + 2a.
        let (g, c, dt) = (1.0, 846.5, 60.0);
        let mut t = [300.0, 310.0];
        exchange_heat(&mut t, g, c, dt);
        let a = g * dt / c;
        assert!(((t[1] - t[0]) - 10.0 / (1.0 + 2.0 * a)).abs() < 1e-12);
    }
}

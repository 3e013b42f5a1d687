//! BPX function values (a number, a table `{"x": [...], "y": [...]}` or an expression in
//! `x`) and how each becomes a constant or a [`Table`] of the model.
//!
//! An expression is compiled once, at load time, to a [`Table::uniform`] over its domain
//! and checked there against the expression it replaces: the expression is evaluated at
//! every interval's midpoint and the table's linear interpolation must match it within the
//! quantity's tolerance, else the points are doubled (1025, 2049, ... up to 65537) until
//! it does. Every grid is exact in binary (its ends and spacing are dyadic), so the points
//! of one level are exactly those of the next and a table written out and read back is
//! recognised as the same uniform table, to the bit.

use super::expr::Expression;
use crate::correlations::Table;

/// The first number of points of a tabulated expression.
pub const FIRST_TABLE_POINTS: usize = 1025;
/// The most points a tabulated expression (or a table in a file) may have.
pub const MAX_TABLE_POINTS: usize = 65537;
/// The most evaluation work one expression may cost at load time: its operations times
/// the points it is evaluated at.
pub const MAX_TABULATION_COST: usize = 50_000_000;
/// Electrolyte concentrations are tabulated over [0, this], mol/m^3 (about 8 M; a power of
/// two, so the grid is exact).
pub const MAX_TABULATED_CONCENTRATION_MOL_M3: f64 = 8192.0;
/// Below this concentration, mol/m^3 (1 % of a nominal 1 M), a property's absolute
/// tolerance is 100 times wider (see [`Quantity::Positive`]).
pub const DILUTE_BELOW_MOL_M3: f64 = 10.0;
/// Where an end of the domain is not finite, the grid starts this fraction of the domain's
/// span inside it instead (2^-20, about 1e-6).
pub const ENDPOINT_INSET: f64 = 1.0 / 1048576.0;

/// What a function's variable `x` is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Domain {
    /// Stoichiometry, [0, 1].
    Stoichiometry,
    /// Electrolyte concentration, [0, 8192] mol/m^3.
    Concentration,
}

impl Domain {
    fn bounds(self) -> (f64, f64) {
        match self {
            Self::Stoichiometry => (0.0, 1.0),
            Self::Concentration => (0.0, MAX_TABULATED_CONCENTRATION_MOL_M3),
        }
    }

    /// Where a property's tolerance is anchored: its value here sets the absolute floor.
    fn reference_x(self) -> f64 {
        match self {
            Self::Stoichiometry => 0.5,
            Self::Concentration => 1000.0,
        }
    }
}

/// What a function describes, for its checks and tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// An open-circuit potential, V: 1e-5 V + 1e-5 |U|.
    Ocp,
    /// An entropic coefficient, V/K: 1e-7 V/K (1e-5 V over 100 K) + 1e-4 relative.
    Entropic,
    /// A transport property that must be positive (a diffusivity, a conductivity, a
    /// thermodynamic factor): 1e-4 relative, with an absolute floor of 1e-4 of its value
    /// at the domain's reference point (θ = 0.5, c = 1000 mol/m^3). Below
    /// [`DILUTE_BELOW_MOL_M3`] the floor is 1e-2 of that value: a term in √c (Debye-Hückel,
    /// in thermodynamic factors) has an unbounded slope at c = 0, which no uniform grid
    /// follows to 1e-4. An electrolyte property may vanish at c = 0 (a conductivity does).
    Positive,
}

impl Quantity {
    fn tolerance(self, reference_value: f64) -> (f64, f64) {
        match self {
            Self::Ocp => (1e-5, 1e-5),
            Self::Entropic => (1e-7, 1e-4),
            Self::Positive => (1e-4 * reference_value.abs(), 1e-4),
        }
    }

    fn must_be_positive(self) -> bool {
        self == Self::Positive
    }
}

/// Checks a value of `quantity` at `x`: finite, and positive where it must be.
fn check_value(quantity: Quantity, domain: Domain, x: f64, y: f64) -> Result<(), String> {
    if !y.is_finite() {
        return Err(format!("is {y} at x = {x}"));
    }
    if quantity.must_be_positive()
        && !(y > 0.0 || (y == 0.0 && domain == Domain::Concentration && x == 0.0))
    {
        return Err(format!("must be positive, but is {y} at x = {x}"));
    }
    Ok(())
}

/// A table read from a file: sorted by x (PyBaMM sorts it), strictly increasing after
/// that, checked, and extended linearly beyond its ends as PyBaMM extends it. A table whose
/// abscissae are exactly those of a uniform grid becomes a [`Table::uniform`].
pub fn table_from_points(
    x: Vec<f64>,
    y: Vec<f64>,
    quantity: Quantity,
    domain: Domain,
) -> Result<Table, String> {
    if x.len() != y.len() {
        return Err(format!(
            "table has {} x values but {} y values",
            x.len(),
            y.len()
        ));
    }
    if x.len() < 2 {
        return Err("table needs at least two points".into());
    }
    if x.len() > MAX_TABLE_POINTS {
        return Err(format!(
            "table has {} points; at most {MAX_TABLE_POINTS} are accepted",
            x.len()
        ));
    }
    let mut points: Vec<(f64, f64)> = x.into_iter().zip(y).collect();
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    if let Some(w) = points.windows(2).find(|w| w[1].0 == w[0].0) {
        return Err(format!("table has two points at x = {}", w[0].0));
    }
    for &(x, y) in &points {
        check_value(quantity, domain, x, y).map_err(|e| format!("table {e}"))?;
    }
    let (x, y): (Vec<f64>, Vec<f64>) = points.into_iter().unzip();
    let n = x.len();
    let (x0, x1) = (x[0], x[n - 1]);
    let h = (x1 - x0) / (n - 1) as f64;
    let uniform = x.iter().enumerate().all(|(i, &v)| v == x0 + i as f64 * h);
    let table = if uniform {
        Table::uniform(x0, x1, y)?
    } else {
        Table::new(x, y)?
    };
    Ok(table.extrapolated())
}

/// The abscissa of point `i` of `n` from `x0` to `x1`, computed exactly as
/// [`Table::uniform`] computes it.
fn grid_point(x0: f64, x1: f64, n: usize, i: usize) -> f64 {
    x0 + i as f64 * ((x1 - x0) / (n - 1) as f64)
}

/// An expression compiled to a uniform table over its domain, checked against it (see the
/// module doc). The error says why, without the field's name.
pub fn tabulate_expression(
    expr: &Expression,
    quantity: Quantity,
    domain: Domain,
) -> Result<(Table, usize), String> {
    let mut stack = Vec::new();
    let mut f = |x: f64| expr.eval_with(x, &mut stack);
    tabulate(&mut f, expr.operations().max(1), quantity, domain)
}

/// `f` (which costs `cost` operations per evaluation) as a uniform table over `domain`,
/// checked at every interval's midpoint; with the number of points.
pub fn tabulate(
    f: &mut dyn FnMut(f64) -> f64,
    cost: usize,
    quantity: Quantity,
    domain: Domain,
) -> Result<(Table, usize), String> {
    let (mut lo, mut hi) = domain.bounds();
    let inset = (hi - lo) * ENDPOINT_INSET;
    if !f(lo).is_finite() {
        lo += inset;
    }
    if !f(hi).is_finite() {
        hi -= inset;
    }
    let x_ref = domain.reference_x();
    let y_ref = f(x_ref);
    check_value(quantity, domain, x_ref, y_ref)?;
    let (atol, rtol) = quantity.tolerance(y_ref);
    let mut spent = 0usize;
    let mut charge = |evaluations: usize| -> Result<(), String> {
        spent = spent.saturating_add(evaluations.saturating_mul(cost));
        if spent > MAX_TABULATION_COST {
            return Err(format!(
                "is too costly to tabulate: {cost} operations at {evaluations} more points \
                 exceed the budget of {MAX_TABULATION_COST} operations"
            ));
        }
        Ok(())
    };
    let mut n = FIRST_TABLE_POINTS;
    charge(n)?;
    let mut ys = Vec::with_capacity(n);
    for i in 0..n {
        let x = grid_point(lo, hi, n, i);
        let y = f(x);
        check_value(quantity, domain, x, y)?;
        ys.push(y);
    }
    loop {
        charge(n - 1)?;
        let mut mids = Vec::with_capacity(n - 1);
        let mut worst = (0.0f64, 0.0f64, 0.0f64); // (error / tolerance, x, error)
        for i in 0..n - 1 {
            // The midpoint is the next level's point 2i + 1, computed as that level does.
            let x = grid_point(lo, hi, 2 * n - 1, 2 * i + 1);
            let y = f(x);
            check_value(quantity, domain, x, y)?;
            let err = (0.5 * (ys[i] + ys[i + 1]) - y).abs();
            let floor = if domain == Domain::Concentration && x < DILUTE_BELOW_MOL_M3 {
                100.0 * atol
            } else {
                atol
            };
            let ratio = err / (floor + rtol * y.abs());
            if ratio > worst.0 || ratio.is_nan() {
                worst = (ratio, x, err);
            }
            mids.push(y);
        }
        if worst.0 <= 1.0 {
            let table = Table::uniform(lo, hi, ys)?.extrapolated();
            return Ok((table, n));
        }
        if n >= MAX_TABLE_POINTS {
            return Err(format!(
                "cannot be tabulated within tolerance ({atol:e} + {rtol:e} |f|) with \
                 {MAX_TABLE_POINTS} points: linear interpolation is off by {:e} at x = {}",
                worst.2, worst.1
            ));
        }
        let next = 2 * n - 1;
        let mut next_ys = Vec::with_capacity(next);
        for i in 0..n - 1 {
            next_ys.push(ys[i]);
            next_ys.push(mids[i]);
        }
        next_ys.push(ys[n - 1]);
        // The even points of the next level are this level's points; recompute any whose
        // abscissa is not bit-for-bit the same (never, on these dyadic grids).
        for (i, y) in next_ys.iter_mut().enumerate().step_by(2) {
            let x = grid_point(lo, hi, next, i);
            if x != grid_point(lo, hi, n, i / 2) {
                *y = f(x);
                check_value(quantity, domain, x, *y)?;
            }
        }
        ys = next_ys;
        n = next;
    }
}

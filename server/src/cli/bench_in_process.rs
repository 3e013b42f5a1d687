//! `battery-sim bench --in-process`: the vector stepper (in the copy the CPU runs and in the
//! baseline copy) and the scalar stepper on the same cells in one run, no server, so that
//! their ratios are measured under the same load.

use anyhow::{ensure, Result};
use battery_model::{Batch, CellConfig, Model, Stepper, VectorIsa};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A batch of `cells` fresh cells spread over SOC 0.3-0.7, stepped by `stepper`.
fn batch_of(model: &Arc<Model>, cells: usize, stepper: Stepper) -> Result<Batch> {
    let mut batch = Batch::new(model.clone()).with_stepper(stepper);
    for i in 0..cells {
        let soc = 0.3 + 0.4 * i as f64 / cells as f64;
        batch
            .push(soc, 298.15, CellConfig::fresh(298.15))
            .map_err(anyhow::Error::msg)?;
    }
    Ok(batch)
}

/// Steps `batch` by `dt_s` for about `budget`, alternating 1C charge and discharge so that
/// its cells stay in range however long it runs; returns (steps, time spent).
fn drive(batch: &mut Batch, dt_s: f64, budget: Duration) -> (u64, Duration) {
    let one_c = batch.model().one_c_a();
    let up = vec![one_c; batch.len()];
    let down = vec![-one_c; batch.len()];
    let start = Instant::now();
    let mut steps = 0u64;
    while steps == 0 || start.elapsed() < budget {
        batch.step(if steps % 2 == 0 { &up } else { &down }, dt_s);
        steps += 1;
    }
    (steps, start.elapsed())
}

/// Cell-steps per second of the default (vector) batch of `cells` at control step `dt_s`.
pub fn cell_steps_per_s(cells: usize, dt_s: f64, seconds: f64) -> Result<f64> {
    let mut batch = batch_of(&Arc::new(Model::nmc_pouch()), cells, Stepper::default())?;
    let (steps, spent) = drive(&mut batch, dt_s, Duration::from_secs_f64(seconds));
    Ok(steps as f64 * cells as f64 / spent.as_secs_f64())
}

/// Runs the three steppers in alternating slices of 0.2 s for `seconds` in all, prints a
/// line per stepper and a last line of JSON.
pub fn run(cells: usize, dt_s: f64, seconds: f64) -> Result<()> {
    ensure!(cells >= 1, "--cells must be at least 1");
    ensure!(
        dt_s.is_finite() && dt_s > 0.0 && dt_s <= 3600.0,
        "--dt must lie in (0, 3600] s"
    );
    let model = Arc::new(Model::nmc_pouch());
    let steppers = [
        Stepper::Vector,
        Stepper::VectorOn(VectorIsa::Baseline),
        Stepper::Scalar,
    ];
    let mut batches = steppers
        .iter()
        .map(|&s| batch_of(&model, cells, s))
        .collect::<Result<Vec<_>>>()?;
    // Interleaved slices: a burst of load from elsewhere falls on all alike.
    let slice = Duration::from_millis(200);
    let mut totals = [(0u64, Duration::ZERO); 3];
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        for (batch, total) in batches.iter_mut().zip(&mut totals) {
            let (steps, spent) = drive(batch, dt_s, slice);
            total.0 += steps;
            total.1 += spent;
        }
    }
    ensure!(
        batches
            .iter()
            .all(|b| b.faults().iter().all(Option::is_none)),
        "a cell faulted during the benchmark"
    );
    let rate =
        |(steps, spent): (u64, Duration)| steps as f64 * cells as f64 * dt_s / spent.as_secs_f64();
    let [vector_rate, baseline_rate, scalar_rate] = totals.map(rate);
    let threads = rayon::current_num_threads();
    let isa = VectorIsa::best();
    for (name, r) in [
        (format!("vector ({isa})"), vector_rate),
        ("vector (baseline)".to_string(), baseline_rate),
        ("scalar".to_string(), scalar_rate),
    ] {
        println!(
            "{name}: {r:.3e} cell-s/s ({:.3e} per thread), {cells} cells, dt {dt_s} s",
            r / threads as f64
        );
    }
    println!(
        "{{\"cells\": {cells}, \"dt_s\": {dt_s}, \"cell_s_per_s\": {vector_rate:.1}, \
         \"scalar_cell_s_per_s\": {scalar_rate:.1}, \"ratio\": {:.3}, \"threads\": {threads}, \
         \"isa\": \"{isa}\", \"baseline_cell_s_per_s\": {baseline_rate:.1}, \
         \"isa_ratio\": {:.3}}}",
        vector_rate / scalar_rate,
        vector_rate / baseline_rate
    );
    Ok(())
}

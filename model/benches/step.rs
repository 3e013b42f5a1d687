//! Cell-stepping throughput: `Batch::step` (parallel, rayon) with the vector stepper (the
//! copy this CPU runs and the baseline copy) and the scalar stepper, against the same cells
//! stepped one after another on one thread by `Model::step` (the baseline, measured in the
//! same run).
//!
//! Throughput is reported as elements/s where one element is one simulated cell-second,
//! i.e. criterion's "elem/s" reads as cell-s/s.

use battery_model::degradation::{DegradationParams, PlatingLaw, SeiLaw};
use battery_model::{Batch, CellConfig, Grid, Model, ParameterSet, Stepper, VectorIsa};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::sync::Arc;

fn batch_of(model: &Arc<Model>, cells: usize, stepper: Stepper) -> Batch {
    let mut b = Batch::new(model.clone()).with_stepper(stepper);
    for i in 0..cells {
        b.push(
            0.3 + 0.4 * (i as f64 / cells as f64),
            298.15,
            CellConfig::fresh(298.15),
        )
        .unwrap();
    }
    b
}

fn bench_step(c: &mut Criterion) {
    let model = Arc::new(Model::nmc_pouch());
    let one_c = model.one_c_a();
    let mut group = c.benchmark_group("step");
    group.sample_size(20);
    for &dt_s in &[1.0, 30.0] {
        for &cells in &[1usize, 64, 1024, 4096] {
            group.throughput(Throughput::Elements((cells as f64 * dt_s) as u64));
            // Alternate charge and discharge so that cells stay in range however long it runs.
            let up = vec![one_c; cells];
            let down = vec![-one_c; cells];
            let mut flip = false;
            let mut batch = batch_of(&model, cells, Stepper::Scalar);
            for (stepper, name) in [
                (Stepper::Vector, "vector"),
                (Stepper::VectorOn(VectorIsa::Baseline), "vector_baseline"),
                (Stepper::Scalar, "scalar"),
            ] {
                batch = batch_of(&model, cells, stepper);
                let id = BenchmarkId::new(format!("batch_{name}_dt{dt_s}s"), cells);
                group.bench_function(id, |b| {
                    b.iter(|| {
                        flip = !flip;
                        batch.step(if flip { &up } else { &down }, dt_s);
                    })
                });
                assert!(batch.faults().iter().all(Option::is_none));
            }
            if cells >= 1024 {
                let cfg = CellConfig::fresh(298.15);
                let mut states: Vec<Vec<f64>> =
                    (0..cells).map(|i| batch.state(i).to_vec()).collect();
                let mut scratch = model.scratch();
                group.bench_function(BenchmarkId::new(format!("serial_dt{dt_s}s"), cells), |b| {
                    b.iter(|| {
                        flip = !flip;
                        let current = if flip { one_c } else { -one_c };
                        for s in states.iter_mut() {
                            model.step(s, &cfg, current, dt_s, &mut scratch).unwrap();
                        }
                    })
                });
            }
        }
    }
    group.finish();
}

/// The vector stepper with the side reactions on (reaction-limited SEI, partially reversible
/// plating) against the same cells without them, 64 cells at the cycler's 10 s step.
fn bench_degradation(c: &mut Criterion) {
    let mut group = c.benchmark_group("degradation");
    group.sample_size(20);
    let (cells, dt_s) = (64usize, 10.0);
    group.throughput(Throughput::Elements((cells as f64 * dt_s) as u64));
    for (name, on) in [("off", false), ("on", true)] {
        let mut p = ParameterSet::nmc_pouch();
        if on {
            p.degradation = DegradationParams {
                sei: SeiLaw::ReactionLimited,
                plating: PlatingLaw::PartiallyReversible,
                ..DegradationParams::default()
            };
        }
        let model = Arc::new(Model::new(p, Grid::default()).unwrap());
        let one_c = model.one_c_a();
        let (up, down) = (vec![one_c; cells], vec![-one_c; cells]);
        let mut batch = batch_of(&model, cells, Stepper::Vector);
        let mut flip = false;
        group.bench_function(
            BenchmarkId::new(format!("vector_{name}_dt10s"), cells),
            |b| {
                b.iter(|| {
                    flip = !flip;
                    batch.step(if flip { &up } else { &down }, dt_s);
                })
            },
        );
        assert!(batch.faults().iter().all(Option::is_none));
        if !on {
            continue;
        }
        // What a pack of ageing cells adds to each step: every cell's capacity, searched
        // from its window at the step before (battery-plant's booking).
        let mut windows = vec![None; cells];
        group.bench_function(
            BenchmarkId::new("vector_on_with_capacity_dt10s", cells),
            |b| {
                b.iter(|| {
                    flip = !flip;
                    batch.step(if flip { &up } else { &down }, dt_s);
                    for (i, w) in windows.iter_mut().enumerate() {
                        let c = model.ocv_capacity(
                            batch.state(i),
                            &batch.configs()[i].ageing,
                            (3.0, 4.2),
                            *w,
                        );
                        *w = Some(c.window);
                    }
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench_step, bench_degradation);
criterion_main!(benches);

//! Cell-stepping throughput: `Batch::step` (parallel, rayon) with the vector stepper (the
//! copy this CPU runs and the baseline copy) and the scalar stepper, against the same cells
//! stepped one after another on one thread by `Model::step` (the baseline, measured in the
//! same run).
//!
//! Throughput is reported as elements/s where one element is one simulated cell-second,
//! i.e. criterion's "elem/s" reads as cell-s/s.
//!
//! `pack/`: the same 960 cells as a plant pack of independent cells and as 80 series strings
//! of 12 (auto-reset episodes, rewards and observations included); the strings' cell-s/s
//! over the independent cells' is printed at the end, measured interleaved in the same run.

use battery_sim::model::{Batch, CellConfig, Model, Stepper, VectorIsa};
use battery_sim::plant::{InitialSpec, Pack, PackConfig, SeriesStrings, Start};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::sync::Arc;
use std::time::{Duration, Instant};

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

/// A pack of `cells` cells, in strings of `series` when given, charging from random SOCs
/// with auto-reset so that it runs as long as the bench does.
fn pack_of(model: &Arc<Model>, cells: usize, series: Option<usize>) -> (Pack, Vec<f64>) {
    let mut cfg = PackConfig::new(model.clone(), "nmc-pouch", cells);
    cfg.strings = series.map(SeriesStrings::of);
    cfg.auto_reset = true;
    cfg.control_step_s = 30.0;
    cfg.initial = InitialSpec::Random {
        start: (Start::Soc(0.3), Start::Soc(0.7)),
        temp_k: None,
    };
    let pack = Pack::new(cfg).unwrap();
    let currents = vec![model.one_c_a(); pack.num_units()];
    (pack, currents)
}

fn bench_strings(c: &mut Criterion) {
    let model = Arc::new(Model::nmc_pouch());
    let (cells, series, dt_s) = (960, 12, 30.0);
    let mut group = c.benchmark_group("pack");
    group.sample_size(20);
    group.throughput(Throughput::Elements((cells as f64 * dt_s) as u64));
    let mut packs = [
        pack_of(&model, cells, None),
        pack_of(&model, cells, Some(series)),
    ];
    for ((pack, currents), name) in packs.iter_mut().zip(["independent", "series12"]) {
        group.bench_function(BenchmarkId::new(name, cells), |b| {
            b.iter(|| pack.step(currents).unwrap())
        });
    }
    group.finish();
    // Interleaved, so that the machine's load falls on both alike.
    let mut elapsed = [Duration::ZERO; 2];
    for _ in 0..40 {
        for ((pack, currents), t) in packs.iter_mut().zip(&mut elapsed) {
            let start = Instant::now();
            pack.step(currents).unwrap();
            *t += start.elapsed();
        }
    }
    println!(
        "pack/series12 over pack/independent, cell-s/s (same cells, interleaved): {:.3}",
        elapsed[0].as_secs_f64() / elapsed[1].as_secs_f64()
    );
}

criterion_group!(benches, bench_step, bench_strings);
criterion_main!(benches);

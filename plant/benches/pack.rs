//! Pack-stepping throughput: the same 960 cells as a plant pack of independent cells and as
//! 80 series strings of 12 (auto-reset episodes, rewards and observations included); the
//! strings' cell-s/s over the independent cells' is printed at the end, measured
//! interleaved in the same run.
//!
//! Throughput is reported as elements/s where one element is one simulated cell-second,
//! i.e. criterion's "elem/s" reads as cell-s/s.

use battery_model::Model;
use battery_plant::{InitialSpec, Pack, PackConfig, SeriesStrings, Start};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::sync::Arc;
use std::time::{Duration, Instant};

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

criterion_group!(benches, bench_strings);
criterion_main!(benches);

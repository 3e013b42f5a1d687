//! Pack-stepping throughput: the same 960 cells as a plant pack of independent cells and as
//! 80 series strings of 12 (auto-reset episodes, rewards and observations included); and a
//! training pack of 16 cells charging at 1.8C with and without the BMS's current limit. Each
//! pair's ratio is printed at the end of its group, measured interleaved in the same run.
//!
//! Throughput is reported as elements/s where one element is one simulated cell-second,
//! i.e. criterion's "elem/s" reads as cell-s/s.

use battery_model::Model;
use battery_plant::{InitialSpec, Pack, PackConfig, SeriesStrings, Start};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A pack of `cells` cells with 30 s steps, charging from random SOCs with auto-reset so
/// that it runs as long as the bench does; `adjust` changes the rest of its configuration.
/// Each unit asks the pack's largest current.
fn pack_of(model: &Arc<Model>, cells: usize, adjust: impl Fn(&mut PackConfig)) -> (Pack, Vec<f64>) {
    let mut cfg = PackConfig::new(model.clone(), "nmc-pouch", cells);
    cfg.auto_reset = true;
    cfg.control_step_s = 30.0;
    cfg.initial = InitialSpec::Random {
        start: (Start::Soc(0.3), Start::Soc(0.7)),
        temp_k: None,
    };
    adjust(&mut cfg);
    let pack = Pack::new(cfg).unwrap();
    let currents = vec![pack.config().max_current_a; pack.num_units()];
    (pack, currents)
}

fn bench_strings(c: &mut Criterion) {
    let model = Arc::new(Model::nmc_pouch());
    let (cells, series, dt_s) = (960, 12, 30.0);
    let mut group = c.benchmark_group("pack");
    group.sample_size(20);
    group.throughput(Throughput::Elements((cells as f64 * dt_s) as u64));
    let one_c_a = model.one_c_a();
    let at_one_c = |cfg: &mut PackConfig| cfg.max_current_a = one_c_a;
    let mut packs = [
        pack_of(&model, cells, at_one_c),
        pack_of(&model, cells, |cfg| {
            at_one_c(cfg);
            cfg.strings = Some(SeriesStrings::of(series));
        }),
    ];
    for ((pack, currents), name) in packs.iter_mut().zip(["independent", "series12"]) {
        group.bench_function(BenchmarkId::new(name, cells), |b| {
            b.iter(|| pack.step(currents).unwrap())
        });
    }
    group.finish();
    // Interleaved, so that the machine's load falls on both alike.
    let elapsed = interleaved(&mut packs, 40);
    println!(
        "pack/series12 over pack/independent, cell-s/s (same cells, interleaved): {:.3}",
        elapsed[0].as_secs_f64() / elapsed[1].as_secs_f64()
    );
}

/// Steps each pack in turn `rounds` times; each one's total time.
fn interleaved(packs: &mut [(Pack, Vec<f64>)], rounds: usize) -> Vec<Duration> {
    let mut elapsed = vec![Duration::ZERO; packs.len()];
    for _ in 0..rounds {
        for ((pack, currents), t) in packs.iter_mut().zip(&mut elapsed) {
            let start = Instant::now();
            pack.step(currents).unwrap();
            *t += start.elapsed();
        }
    }
    elapsed
}

fn bench_bms_limit(c: &mut Criterion) {
    // The lifetime benchmark's training pack: 16 cells from SOC 0.3-0.7 at 1.8C, 60 s steps,
    // so that about half the steps end at 4.2 V and the limit searches their current.
    let model = Arc::new(Model::nmc_pouch());
    let (cells, dt_s) = (16, 60.0);
    let mut group = c.benchmark_group("bms_limit");
    group.sample_size(20);
    group.throughput(Throughput::Elements((cells as f64 * dt_s) as u64));
    let mut packs: Vec<(Pack, Vec<f64>)> = [false, true]
        .into_iter()
        .map(|limited| {
            pack_of(&model, cells, |cfg| {
                cfg.control_step_s = dt_s;
                cfg.bms_current_limit = limited;
            })
        })
        .collect();
    for ((pack, currents), name) in packs.iter_mut().zip(["off", "on"]) {
        group.bench_function(BenchmarkId::new(name, cells), |b| {
            b.iter(|| pack.step(currents).unwrap())
        });
    }
    group.finish();
    let elapsed = interleaved(&mut packs, 200);
    println!(
        "bms_limit/on over bms_limit/off, step time (same cells, interleaved): {:.2}",
        elapsed[1].as_secs_f64() / elapsed[0].as_secs_f64()
    );
}

criterion_group!(benches, bench_strings, bench_bms_limit);
criterion_main!(benches);

//! The roofline of the vector stepper: its floating-point work per cell-step against the
//! rate this core reaches on a kernel of nothing but independent floating-point chains.
//!
//! Prints, for a batch of 64 cells of `Model::nmc_pouch()` at 1C (degradation off and on;
//! the step alternates charge and discharge, which runs the same operations, so that the
//! cells stay in range), the time per cell-step on one thread, the achieved GFLOP/s, and
//! the peak of three kernels measured on this core: the clock (a chain of dependent integer
//! adds, one cycle each), AVX-512 FMA (24 independent chains of `vfmadd231pd zmm`, 16 flops
//! each) and AVX2 without FMA (8 `vmulpd` and 8 `vaddpd ymm` chains, 4 flops each: the
//! instructions the stepper's AVX2 copy is built from).
//!
//! The flops per cell-step are exact counts, not measured here: the generic stepper
//! (`Model::advance`) is private, so they were counted on a scratch copy of the crate that
//! made it public and ran it over a `Real` whose operations increment counters (data
//! independent: the same at every state of charge and step), with the vector functions
//! counted from `lanes.rs` as the operations they execute per lane (exp 19, exp_m1 24, ln 38,
//! asinh 42, sin_cos 47); an operator-counting `Lanes` in the same copy matched both to the
//! operation. Under callgrind the AVX2 copy executes one `ymm` add, sub, mul, div or sqrt
//! per 4 of these flops to within 0.1 % at 10 s steps (1.3 % fewer at 60 s steps). See
//! docs/performance.md ("Roofline").
//!
//! `cargo run --release -p battery-model --example roofline`

use battery_model::degradation::{DegradationParams, PlatingLaw, SeiLaw};
use battery_model::{Batch, CellConfig, Grid, Model, Outputs, ParameterSet};
use std::sync::Arc;
use std::time::Instant;

/// Cells in the timed batch.
const CELLS: usize = 64;

/// Samples per timing: short ones, so that on a shared machine some run undisturbed.
const SAMPLES: usize = 51;

/// Flops per cell-step of the vector stepper at 10 s and 60 s steps, degradation off and on
/// (the scratch copy's counts; see the module comment).
const FLOPS_PER_CELL_STEP: [(bool, f64, u64); 4] = [
    (false, 10.0, 5_461),
    (false, 60.0, 29_156),
    (true, 10.0, 5_618),
    (true, 60.0, 30_098),
];

fn model(degradation: bool) -> Arc<Model> {
    let mut p = ParameterSet::nmc_pouch();
    if degradation {
        p.degradation = DegradationParams {
            sei: SeiLaw::ReactionLimited,
            plating: PlatingLaw::PartiallyReversible,
            ..DegradationParams::default()
        };
    }
    Arc::new(Model::new(p, Grid::default()).expect("default grid is valid"))
}

fn batch_of(model: &Arc<Model>) -> Batch {
    let mut b = Batch::new(model.clone());
    for i in 0..CELLS {
        let soc = 0.3 + 0.4 * (i as f64 / CELLS as f64);
        b.push(soc, 298.15, CellConfig::fresh(298.15))
            .expect("a valid cell");
    }
    b
}

/// The median and the least time of one cell-step over [`SAMPLES`] samples of
/// `steps_per_sample` batch steps, ns.
fn ns_per_cell_step(model: &Arc<Model>, dt_s: f64, steps_per_sample: usize) -> (f64, f64) {
    let mut batch = batch_of(model);
    let up = vec![model.one_c_a(); CELLS];
    let down = vec![-model.one_c_a(); CELLS];
    let mut run = |steps: usize| {
        for s in 0..steps {
            batch.step(if s % 2 == 0 { &up } else { &down }, dt_s);
        }
    };
    run(steps_per_sample);
    let mut samples_ns: Vec<f64> = (0..SAMPLES)
        .map(|_| {
            let start = Instant::now();
            run(steps_per_sample);
            start.elapsed().as_nanos() as f64 / (steps_per_sample * CELLS) as f64
        })
        .collect();
    assert!(batch.faults().iter().all(Option::is_none), "a cell faulted");
    samples_ns.sort_by(f64::total_cmp);
    (samples_ns[SAMPLES / 2], samples_ns[0])
}

/// Iterations of each peak kernel per sample; the best of [`SAMPLES`] samples is reported.
const KERNEL_ITERATIONS: u64 = 250_000;

/// The best rate of `kernel`, which performs `ops_per_iteration` operations per iteration, in
/// operations per ns (= G operations/s).
fn best_g_ops_per_s(ops_per_iteration: f64, kernel: impl Fn(u64)) -> f64 {
    (0..SAMPLES)
        .map(|_| {
            let start = Instant::now();
            kernel(KERNEL_ITERATIONS);
            ops_per_iteration * KERNEL_ITERATIONS as f64 / start.elapsed().as_nanos() as f64
        })
        .fold(0.0, f64::max)
}

/// 64 dependent integer adds per iteration: one cycle each.
#[cfg(target_arch = "x86_64")]
fn add_chain(iterations: u64) {
    // SAFETY: integer adds and a loop on registers the asm declares.
    unsafe {
        std::arch::asm!(
            "2:", ".rept 64", "add {x}, 1", ".endr", "dec {n}", "jnz 2b",
            x = inout(reg) 0u64 => _, n = inout(reg) iterations => _,
            options(nomem, nostack),
        );
    }
}

/// 24 independent `vfmadd231pd zmm` chains per iteration: 24 * 8 * 2 flops.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_zmm(iterations: u64) {
    std::arch::asm!(
        "vpxorq zmm30, zmm30, zmm30", "vpxorq zmm31, zmm31, zmm31",
        ".irp r, 0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23",
        "vpxorq zmm\\r, zmm\\r, zmm\\r", ".endr",
        "2:",
        ".irp r, 0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23",
        "vfmadd231pd zmm\\r, zmm30, zmm31", ".endr",
        "dec {n}", "jnz 2b",
        n = inout(reg) iterations => _,
        out("zmm0") _, out("zmm1") _, out("zmm2") _, out("zmm3") _, out("zmm4") _,
        out("zmm5") _, out("zmm6") _, out("zmm7") _, out("zmm8") _, out("zmm9") _,
        out("zmm10") _, out("zmm11") _, out("zmm12") _, out("zmm13") _, out("zmm14") _,
        out("zmm15") _, out("zmm16") _, out("zmm17") _, out("zmm18") _, out("zmm19") _,
        out("zmm20") _, out("zmm21") _, out("zmm22") _, out("zmm23") _, out("zmm30") _,
        out("zmm31") _,
        options(nomem, nostack),
    );
}

/// 8 independent `vmulpd ymm` and 8 `vaddpd ymm` chains per iteration (each of a register
/// with itself, all zeros): 16 * 4 flops.
///
/// # Safety
/// The CPU must support AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn mul_add_ymm(iterations: u64) {
    std::arch::asm!(
        ".irp r, 0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15",
        "vxorpd ymm\\r, ymm\\r, ymm\\r", ".endr",
        "2:",
        ".irp r, 0,1,2,3,4,5,6,7", "vmulpd ymm\\r, ymm\\r, ymm\\r", ".endr",
        ".irp r, 8,9,10,11,12,13,14,15", "vaddpd ymm\\r, ymm\\r, ymm\\r", ".endr",
        "dec {n}", "jnz 2b",
        n = inout(reg) iterations => _,
        out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _, out("ymm4") _,
        out("ymm5") _, out("ymm6") _, out("ymm7") _, out("ymm8") _, out("ymm9") _,
        out("ymm10") _, out("ymm11") _, out("ymm12") _, out("ymm13") _, out("ymm14") _,
        out("ymm15") _,
        options(nomem, nostack),
    );
}

#[cfg(target_arch = "x86_64")]
fn main() {
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a thread pool");
    let clock_ghz = best_g_ops_per_s(64.0, add_chain);
    println!("clock (dependent integer adds): {clock_ghz:.2} GHz");
    let fma_gflop_per_s = is_x86_feature_detected!("avx512f").then(|| {
        // SAFETY: the CPU has AVX-512F, checked above.
        best_g_ops_per_s(24.0 * 16.0, |n| unsafe { fma_zmm(n) })
    });
    // SAFETY: AVX2 implies AVX, and the stepper's AVX2 copy is what this ceiling is for.
    let avx2_gflop_per_s = is_x86_feature_detected!("avx2")
        .then(|| best_g_ops_per_s(16.0 * 4.0, |n| unsafe { mul_add_ymm(n) }));
    for (name, gflop_per_s) in [
        ("AVX-512 FMA", fma_gflop_per_s),
        ("AVX2 mul+add, no FMA", avx2_gflop_per_s),
    ] {
        match gflop_per_s {
            Some(g) => println!(
                "peak {name}: {g:.1} GFLOP/s per core ({:.1} flops/cycle)",
                g / clock_ghz
            ),
            None => println!("peak {name}: this CPU lacks the instructions"),
        }
    }
    let state_len = model(false).state_len();
    // The stream a cell-step cannot avoid: its state row read and written, its outputs
    // written, its configuration and current read.
    let row_bytes = |n: usize| {
        2 * n * std::mem::size_of::<f64>()
            + std::mem::size_of::<Outputs>()
            + std::mem::size_of::<CellConfig>()
            + std::mem::size_of::<f64>()
    };
    println!(
        "states per cell: {state_len}; bytes per cell-step: {}",
        row_bytes(state_len)
    );
    println!(
        "degradation  dt_s  flops/cell-step  flops/byte  ns/cell-step, median (least)  \
         GFLOP/s per core, median (best)  of FMA peak  of AVX2 peak"
    );
    for (degradation, dt_s, flops) in FLOPS_PER_CELL_STEP {
        let m = model(degradation);
        // Even, so that each sample charges as much as it discharges.
        let steps_per_sample = 2 * (1000.0 / dt_s) as usize;
        let (median_ns, least_ns) =
            one_thread.install(|| ns_per_cell_step(&m, dt_s, steps_per_sample));
        let gflop_per_s = flops as f64 / median_ns;
        let of = |peak: Option<f64>| {
            peak.map_or("-".into(), |p| format!("{:.1} %", 100.0 * gflop_per_s / p))
        };
        println!(
            "{:<11}  {dt_s:>4}  {flops:>15}  {:>10.1}  {median_ns:>20.0} ({least_ns:>5.0})  \
             {gflop_per_s:>23.2} ({:>5.2})  {:>11}  {:>12}",
            if degradation { "on" } else { "off" },
            flops as f64 / row_bytes(m.state_len()) as f64,
            flops as f64 / least_ns,
            of(fma_gflop_per_s),
            of(avx2_gflop_per_s),
        );
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn main() {
    println!("the peak kernels are x86-64 assembly");
}

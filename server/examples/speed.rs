use battery_sim::model::*;
use std::sync::Arc;
fn main() {
    let m = Arc::new(Model::nmc_pouch());
    for &(n, dt) in &[(1usize, 1.0), (1024, 1.0), (1024, 30.0), (4096, 30.0)] {
        let mut b = Batch::new(m.clone());
        for _ in 0..n {
            b.push(0.3, 298.15, CellConfig::fresh(298.15)).unwrap();
        }
        let up = vec![61.9; n];
        let down = vec![-61.9; n];
        let steps = (200_000 / n).max(5);
        let t0 = std::time::Instant::now();
        for k in 0..steps {
            b.step(if k % 2 == 0 { &up } else { &down }, dt);
        }
        assert!(b.faults().iter().all(|f| f.is_none()));
        let el = t0.elapsed().as_secs_f64();
        println!(
            "n {n} dt {dt}: {:.3} us/cell-step, {:.3e} cell-s/s",
            el / (steps * n) as f64 * 1e6,
            (steps * n) as f64 * dt / el
        );
    }
}

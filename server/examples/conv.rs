use battery_sim::model::*;
fn run(sub: f64, dt: f64) -> Vec<f64> {
    let m = Model::nmc_pouch().with_max_substep_s(sub);
    let cfg = CellConfig::fresh(298.15);
    let mut s = m.initial_state(0.3, 298.15, &cfg).unwrap();
    let mut sc = m.scratch();
    let i = m.one_c_a();
    let mut v = vec![];
    let mut t = 0.0;
    while t < 1620.0 {
        v.push(m.step(&mut s, &cfg, i, dt, &mut sc).unwrap().voltage_v);
        t += dt;
    }
    v
}
fn main() {
    for dt in [1.0, 10.0, 30.0, 60.0] {
        let r = run(0.05, dt);
        let mut prev: Option<Vec<f64>> = None;
        for sub in [60.0, 30.0, 10.0, 5.0, 2.0, 1.0, 0.5] {
            if sub > dt * 1.0001 && sub != 60.0 {
                continue;
            }
            let v = run(sub, dt);
            let err = v
                .iter()
                .zip(&r)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let halving = prev.as_ref().map(|p| {
                p.iter()
                    .zip(&v)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            });
            println!(
                "dt {dt} sub {sub}: max|dV| vs 0.05s = {:.4} mV, vs previous = {:?}",
                err * 1e3,
                halving.map(|h| h * 1e3)
            );
            prev = Some(v);
        }
    }
}

use battery_sim::model::*;
fn main() {
    let sub: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(2.0);
    let m = Model::nmc_pouch().with_max_substep_s(sub);
    let cfg = CellConfig::fresh(298.15);
    let mut s = m.initial_state(0.3, 298.15, &cfg).unwrap();
    let mut sc = m.scratch();
    let i = m.one_c_a();
    let rdr = std::fs::read_to_string("../../shared/reference/data/spmet_lgc_1C_cc.csv").unwrap();
    let rows: Vec<Vec<f64>> = rdr
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let o0 = m.evaluate(&s, &cfg, i, &mut sc);
    println!(
        "t=0 V {:.5} ref {:.5} ocv {:.5}",
        o0.voltage_v,
        rows[0][2],
        m.ocv_at_soc(0.3, &Ageing::default())
    );
    let mut se = 0.0;
    let mut n = 0;
    let mut tcut = None;
    for r in rows.iter().skip(1) {
        let o = m.step(&mut s, &cfg, i, 1.0, &mut sc).unwrap();
        let dv = o.voltage_v - r[2];
        se += dv * dv;
        n += 1;
        if tcut.is_none() && o.voltage_v >= 4.2 {
            tcut = Some(r[0]);
        }
        if (r[0] as i64) % 200 == 0 {
            println!(
                "t {} V {:.5} ref {:.5} dV {:+.2} mV T {:.3} ref {:.3} soc {:.4} ref {:.4}",
                r[0],
                o.voltage_v,
                r[2],
                dv * 1e3,
                o.temp_k,
                r[3],
                o.soc,
                r[4]
            );
        }
    }
    println!("rms {:.3} mV cut {:?}", (se / n as f64).sqrt() * 1e3, tcut);
}

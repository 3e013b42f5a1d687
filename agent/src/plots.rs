//! Learning curves (the paper's Fig. 2, a-e) and validation trajectories beside baselines.

use crate::run::records::{read_metrics, EpisodeRow, METRICS_FILE};
use anyhow::Result;
use battery_model::Outputs;
use battery_plant::simulate::plot::{ensure_font, trajectories_png, Series};
use battery_plant::simulate::{Limits, Sample};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Samples for the trajectory plot from rows `t_s, current_a, voltage_v, temp_k, soc`.
pub fn samples(rows: &[[f64; 5]]) -> Vec<Sample> {
    rows.iter()
        .map(|r| Sample {
            t_s: r[0],
            outputs: Outputs {
                current_a: r[1],
                voltage_v: r[2],
                temp_k: r[3],
                soc: r[4],
                ..Outputs::default()
            },
        })
        .collect()
}

/// The validation trajectory of each labelled run in one figure.
pub fn validation_png(
    path: &Path,
    title: &str,
    runs: &[(&str, &[[f64; 5]])],
    limits: Limits,
) -> Result<()> {
    let owned: Vec<(String, Vec<Sample>)> = runs
        .iter()
        .map(|(l, r)| (l.to_string(), samples(r)))
        .collect();
    let series: Vec<Series<'_>> = owned
        .iter()
        .map(|(l, s)| Series {
            label: l,
            samples: s,
        })
        .collect();
    trajectories_png(path, title, &series, Some(limits))
}

/// Two-sided 95 % Student-t quantile for `n - 1` degrees of freedom.
fn t95(n: usize) -> f64 {
    const T: [f64; 10] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    ];
    if n < 2 {
        0.0
    } else {
        T.get(n - 2).copied().unwrap_or(1.96)
    }
}

/// Mean and 95 % half-width of the finite values.
pub fn mean_ci(xs: &[f64]) -> Option<(f64, f64)> {
    let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    Some((mean, t95(v.len()) * (var / n).sqrt()))
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// Training returns are noisy (exploration): panel (a) shows their running mean.
const TRAIN_WINDOW: usize = 50;

fn smooth_train_returns(rows: &[EpisodeRow]) -> Vec<EpisodeRow> {
    let mut out = rows.to_vec();
    for (i, row) in out.iter_mut().enumerate() {
        let w = &rows[i.saturating_sub(TRAIN_WINDOW - 1)..=i];
        row.train_return = w.iter().map(|r| r.train_return).sum::<f64>() / w.len() as f64;
    }
    out
}

/// One point of a learning curve: the mean over seeds and its 95 % band at an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandPoint {
    /// Training episode.
    pub episode: f64,
    /// Mean over the seeds with a value there.
    pub mean: f64,
    /// Lower edge of the band, clipped to the quantity's range.
    pub lo: f64,
    /// Upper edge of the band, clipped likewise.
    pub hi: f64,
}

/// Mean and 95 % band of `pick` over seeds at each episode; episodes where no seed has a
/// value yet (NaN before the first evaluation) get no point.
pub fn band(
    seeds: &[Vec<EpisodeRow>],
    episodes: usize,
    pick: fn(&EpisodeRow) -> f64,
    range: (f64, f64),
) -> Vec<BandPoint> {
    (0..episodes)
        .filter_map(|e| {
            let xs: Vec<f64> = seeds.iter().filter_map(|s| s.get(e)).map(pick).collect();
            mean_ci(&xs).map(|(m, h)| BandPoint {
                episode: (e + 1) as f64,
                mean: m,
                lo: (m - h).clamp(range.0, range.1),
                hi: (m + h).clamp(range.0, range.1),
            })
        })
        .collect()
}

/// Learning curves: per episode, mean over seeds with a 95 % band, one colour per label.
pub fn learning_curves_png(
    path: &Path,
    title: &str,
    groups: &[(&str, Vec<Vec<EpisodeRow>>)],
) -> Result<()> {
    ensure_font()?;
    let smoothed: Vec<(&str, Vec<Vec<EpisodeRow>>)> = groups
        .iter()
        .map(|(l, seeds)| (*l, seeds.iter().map(|s| smooth_train_returns(s)).collect()))
        .collect();
    let groups = smoothed.as_slice();
    type Pick = fn(&EpisodeRow) -> f64;
    // Each quantity with its physical range: returns are never positive (every reward is
    // <= 0), violations and times never negative.
    const RETURN: (f64, f64) = (f64::NEG_INFINITY, 0.0);
    const NON_NEGATIVE: (f64, f64) = (0.0, f64::INFINITY);
    let panels: [(&str, Pick, (f64, f64)); 5] = [
        ("(a) train return, 50-ep mean", |r| r.train_return, RETURN),
        ("(b) test return", |r| r.test_return, RETURN),
        (
            "(c) max V - V_max (V)",
            |r| r.max_voltage_violation_v,
            NON_NEGATIVE,
        ),
        (
            "(d) max T - T_max (K)",
            |r| r.max_temp_violation_k,
            NON_NEGATIVE,
        ),
        (
            "(e) charge time (min)",
            |r| r.charge_time_s / 60.0,
            NON_NEGATIVE,
        ),
    ];
    let root = BitMapBackend::new(path, (1200, 1300)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 26))?;
    let areas = root.split_evenly((5, 1));
    let episodes = groups
        .iter()
        .flat_map(|(_, seeds)| seeds.iter().map(Vec::len))
        .max()
        .unwrap_or(1)
        .max(2);
    for (k, (area, (name, pick, range))) in areas.iter().zip(panels).enumerate() {
        let curves: Vec<Vec<BandPoint>> = groups
            .iter()
            .map(|(_, seeds)| band(seeds, episodes, pick, range))
            .collect();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for c in &curves {
            for p in c {
                lo = lo.min(p.lo);
                hi = hi.max(p.hi);
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-2 {
            // A flat curve (no violations at all): give the axis a readable span.
            (lo, hi) = (lo - 5e-3, hi + 5e-3);
        }
        let pad = (hi - lo) * 0.05;
        // Keep the axis inside the quantity's range too (no negative violations).
        let (lo, hi) = ((lo - pad).max(range.0), (hi + pad).min(range.1));
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(if k == 4 { 40 } else { 20 })
            .y_label_area_size(70)
            .build_cartesian_2d(1.0..episodes as f64, lo..hi)?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(name)
            .label_style(("sans-serif", 14))
            .light_line_style(WHITE);
        if k == 4 {
            mesh.x_desc("episode");
        }
        mesh.draw()?;
        for (g, c) in curves.iter().enumerate() {
            let color = COLORS[g % COLORS.len()];
            if c.iter().any(|p| p.hi > p.lo) {
                let band: Vec<(f64, f64)> = c
                    .iter()
                    .map(|p| (p.episode, p.hi))
                    .chain(c.iter().rev().map(|p| (p.episode, p.lo)))
                    .collect();
                chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled())))?;
            }
            let line = chart.draw_series(LineSeries::new(
                c.iter().map(|p| (p.episode, p.mean)),
                color.stroke_width(2),
            ))?;
            if k == 0 {
                let label = groups[g].0;
                line.label(label).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
        }
        if k == 0 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()?;
        }
    }
    root.present()?;
    Ok(())
}

/// The learning curves of run directories (several: mean and 95 % band) in one figure.
pub fn runs_png(runs: &[PathBuf], out: &Path) -> Result<()> {
    let seeds = runs
        .iter()
        .map(|r| read_metrics(&r.join(METRICS_FILE)))
        .collect::<Result<Vec<_>>>()?;
    learning_curves_png(out, "DDPG learning curves", &[("runs", seeds)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_interval_uses_student_t() {
        let (m, h) = mean_ci(&[1.0, 2.0, 3.0]).unwrap();
        // std 1, n 3: 4.303 / sqrt(3).
        assert!((m - 2.0).abs() < 1e-12 && (h - 4.303 / 3f64.sqrt()).abs() < 1e-9);
        // Five seeds: sample std of 1..5 is sqrt(2.5); t(0.975, 4) = 2.776.
        let (m, h) = mean_ci(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        assert!((m - 3.0).abs() < 1e-12 && (h - 2.776 * (2.5f64 / 5.0).sqrt()).abs() < 1e-9);
        assert_eq!(mean_ci(&[f64::NAN]), None);
    }

    #[test]
    fn bands_start_at_the_first_evaluation_and_stay_in_range() {
        let seed = |times: &[f64]| -> Vec<EpisodeRow> {
            times
                .iter()
                .map(|&t| EpisodeRow {
                    charge_time_s: t,
                    ..Default::default()
                })
                .collect()
        };
        // Two seeds, no evaluation before episode 3; wide spread near zero.
        let seeds = [
            seed(&[f64::NAN, f64::NAN, 60.0, 600.0]),
            seed(&[f64::NAN, f64::NAN, 6000.0, 660.0]),
        ];
        let b = band(&seeds, 4, |r| r.charge_time_s / 60.0, (0.0, f64::INFINITY));
        assert_eq!(b.len(), 2, "no point before the first evaluation");
        assert_eq!(b[0].episode, 3.0);
        assert_eq!(b[0].lo, 0.0, "a t-band of a time is clipped at zero");
        assert!(b[0].hi > b[0].mean && b[1].lo > 0.0);
    }
}

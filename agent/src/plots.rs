//! Learning curves (the paper's Fig. 2, a-e) and validation trajectories beside baselines.

use crate::run::records::{read_metrics, EpisodeRow, METRICS_FILE};
use anyhow::Result;
use battery_model::Outputs;
use battery_plant::simulate::plot::{
    ensure_font, tick_label, ticks, trajectories_png, Legend, Mark, Series, TickedAxis,
};
use battery_plant::simulate::{Limits, Sample};
use plotters::coord::ranged1d::Ranged;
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

/// One panel of the learning curves: its axis name, the quantity, its physical range, and
/// whether its axis is logarithmic.
struct Panel {
    name: &'static str,
    pick: fn(&EpisodeRow) -> f64,
    range: (f64, f64),
    log: bool,
}

/// Each quantity with its physical range: returns are never positive (every reward is
/// <= 0), violations and times never negative. The charge time is on a log axis: before
/// convergence a seed that idles takes up to the step cap (hundreds of minutes), and on a
/// linear axis the converged 20 minutes would lie flat on the floor.
const PANELS: [Panel; 5] = [
    Panel {
        name: "(a) train return, 50-ep mean",
        pick: |r| r.train_return,
        range: (f64::NEG_INFINITY, 0.0),
        log: false,
    },
    Panel {
        name: "(b) test return",
        pick: |r| r.test_return,
        range: (f64::NEG_INFINITY, 0.0),
        log: false,
    },
    Panel {
        name: "(c) max V - V_max (V)",
        pick: |r| r.max_voltage_violation_v,
        range: (0.0, f64::INFINITY),
        log: false,
    },
    Panel {
        name: "(d) max T - T_max (K)",
        pick: |r| r.max_temp_violation_k,
        range: (0.0, f64::INFINITY),
        log: false,
    },
    Panel {
        name: "(e) charge time (min, log)",
        pick: |r| r.charge_time_s / 60.0,
        range: (0.0, f64::INFINITY),
        log: true,
    },
];

/// Learning curves: per episode, mean over seeds with a 95 % band, one colour per label
/// (the legend in a strip above the panels).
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
    let root = BitMapBackend::new(path, (1200, 1300)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 26))?;
    let entries = smoothed
        .iter()
        .enumerate()
        .map(|(g, (label, _))| (label.to_string(), Mark::Line(COLORS[g % COLORS.len()])))
        .collect();
    let legend = Legend::new(&root, entries)?;
    let (strip, root) = root.split_vertically(legend.height());
    legend.draw(&strip)?;
    let episodes = smoothed
        .iter()
        .flat_map(|(_, seeds)| seeds.iter().map(Vec::len))
        .max()
        .unwrap_or(1)
        .max(2);
    let areas = root.split_evenly((PANELS.len(), 1));
    for (k, (area, panel)) in areas.iter().zip(&PANELS).enumerate() {
        let curves: Vec<Vec<BandPoint>> = smoothed
            .iter()
            .map(|(_, seeds)| band(seeds, episodes, panel.pick, panel.range))
            .collect();
        draw_learning_panel(area, k == PANELS.len() - 1, episodes, panel, &curves)?;
    }
    root.present()?;
    Ok(())
}

/// The extent of a panel's axis over `curves`, padded, inside the quantity's range.
fn linear_extent(curves: &[Vec<BandPoint>], range: (f64, f64)) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in curves.iter().flatten() {
        lo = lo.min(p.lo);
        hi = hi.max(p.hi);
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
    ((lo - pad).max(range.0), (hi + pad).min(range.1))
}

/// The extent of a log axis over `curves`: from the power of ten below the smallest mean
/// to a little above the highest band edge.
fn log_extent(curves: &[Vec<BandPoint>]) -> (f64, f64) {
    let points = || curves.iter().flatten();
    let lo = points()
        .map(|p| p.mean)
        .filter(|m| *m > 0.0)
        .fold(f64::INFINITY, f64::min);
    let hi = points().map(|p| p.hi).fold(f64::NEG_INFINITY, f64::max);
    if !(lo.is_finite() && hi.is_finite()) {
        return (10.0, 100.0);
    }
    let lo = 10f64.powf(lo.log10().floor());
    (lo, (hi * 1.2).max(lo * 2.0))
}

/// 1, 2, 3 and 5 times the powers of ten within `lo..=hi`.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let (first, last) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (first..=last)
        .flat_map(|e| [1.0, 2.0, 3.0, 5.0].map(|m| m * 10f64.powi(e)))
        .filter(|v| (lo * (1.0 - 1e-9)..=hi).contains(v))
        .collect()
}

/// A panel's vertical axis, and how a value is placed on it and a tick labelled.
struct Scale {
    axis: TickedAxis,
    to_axis: fn(f64) -> f64,
    label: fn(&f64) -> String,
}

impl Scale {
    /// The axis of `panel` over `curves`: linear, or for a log panel log10 of the quantity
    /// with ticks labelled in the quantity.
    fn of(panel: &Panel, curves: &[Vec<BandPoint>]) -> Self {
        if panel.log {
            let (lo, hi) = log_extent(curves);
            let ticks = log_ticks(lo, hi).into_iter().map(f64::log10).collect();
            Self {
                axis: TickedAxis::new(lo.log10()..hi.log10(), ticks),
                to_axis: f64::log10,
                label: |t| tick_label(&10f64.powf(*t)),
            }
        } else {
            let (lo, hi) = linear_extent(curves, panel.range);
            Self {
                axis: TickedAxis::new(lo..hi, ticks(lo, hi, 4, 0.0)),
                to_axis: |v| v,
                label: tick_label,
            }
        }
    }
}

/// Draws one panel of learning curves into `area` over `episodes` (the axis named on the
/// `last` panel): each group's band and mean.
fn draw_learning_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    last: bool,
    episodes: usize,
    panel: &Panel,
    curves: &[Vec<BandPoint>],
) -> Result<()> {
    let Scale {
        axis,
        to_axis: y,
        label,
    } = Scale::of(panel, curves);
    let floor = axis.range().start;
    let at = |v: f64| y(v).max(floor);
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        // Room for the last tick's label, centred on the right edge.
        .margin_right(24)
        .x_label_area_size(if last { 40 } else { 20 })
        .y_label_area_size(70)
        .build_cartesian_2d(
            TickedAxis::new(1.0..episodes as f64, ticks(1.0, episodes as f64, 5, 1.0)),
            axis,
        )?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(panel.name)
        .label_style(("sans-serif", 14))
        .x_label_formatter(&tick_label)
        .y_label_formatter(&label)
        .light_line_style(WHITE);
    if last {
        mesh.x_desc("episode");
    }
    mesh.draw()?;
    for (g, c) in curves.iter().enumerate() {
        let color = COLORS[g % COLORS.len()];
        if c.iter().any(|p| p.hi > p.lo) {
            let band: Vec<(f64, f64)> = c
                .iter()
                .map(|p| (p.episode, at(p.hi)))
                .chain(c.iter().rev().map(|p| (p.episode, at(p.lo))))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled())))?;
        }
        chart.draw_series(LineSeries::new(
            c.iter().map(|p| (p.episode, at(p.mean))),
            color.stroke_width(2),
        ))?;
    }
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
    fn the_charge_time_axis_is_logarithmic_with_round_ticks() {
        let point = |mean: f64, hi: f64| BandPoint {
            episode: 1.0,
            mean,
            lo: 0.0,
            hi,
        };
        let (lo, hi) = log_extent(&[vec![point(21.0, 21.0), point(240.0, 860.0)]]);
        assert_eq!(lo, 10.0);
        assert!((hi - 1032.0).abs() < 1e-9);
        assert_eq!(
            log_ticks(lo, hi),
            [10.0, 20.0, 30.0, 50.0, 100.0, 200.0, 300.0, 500.0, 1000.0]
        );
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

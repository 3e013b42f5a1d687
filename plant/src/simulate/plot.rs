//! PNG plots of trajectories: current, voltage, temperature and SOC against time.

use super::protocols::{Bound, Limits, Sample, Trajectory};
use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// Where Debian (`fonts-dejavu-core`) and other distributions keep a plain sans font.
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers a system TrueType font with plotters once; plotters draws no text without one.
pub fn ensure_font() -> Result<()> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let bytes = FONT_PATHS
            .iter()
            .find_map(|p| std::fs::read(p).ok())
            .ok_or_else(|| {
                format!(
                    "no font found at {}; install fonts-dejavu-core",
                    FONT_PATHS.join(" or ")
                )
            })?;
        let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, leaked)
            .map_err(|_| "font file could not be parsed".to_string())
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// One labelled trajectory to draw.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Its samples.
    pub samples: &'a [Sample],
}

const COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
];

/// Light fill of the phases in which `bound` set the current.
fn phase_color(bound: Bound) -> RGBColor {
    match bound {
        Bound::Current => RGBColor(222, 235, 247),
        Bound::Voltage => RGBColor(253, 224, 191),
        Bound::Temperature => RGBColor(251, 212, 212),
        Bound::Plating => RGBColor(210, 238, 205),
        Bound::Domain => RGBColor(225, 225, 225),
    }
}

/// Contiguous stretches of one bound, as (start min, end min, bound).
fn phases(traj: &Trajectory) -> Vec<(f64, f64, Bound)> {
    let mut out: Vec<(f64, f64, Bound)> = Vec::new();
    for (pair, &bound) in traj.samples.windows(2).zip(&traj.bounds[1..]) {
        let (t0, t1) = (pair[0].t_s / 60.0, pair[1].t_s / 60.0);
        match out.last_mut() {
            Some(last) if last.2 == bound => last.1 = t1,
            _ => out.push((t0, t1, bound)),
        }
    }
    out
}

/// Draws current, voltage, temperature (and with a plating limit, the plating overpotential)
/// and SOC of every series into a PNG, with the limits as dashed lines.
pub fn trajectories_png(
    path: &Path,
    title: &str,
    series: &[Series<'_>],
    limits: Option<Limits>,
) -> Result<()> {
    draw(path, title, series, limits, &[])
}

/// Draws one trajectory like [`trajectories_png`], its background shaded by what set the
/// current (the CSV's `limit` column), with a legend of the phases.
pub fn trajectory_png(path: &Path, title: &str, traj: &Trajectory, limits: Limits) -> Result<()> {
    let series = [Series {
        label: "cell",
        samples: &traj.samples,
    }];
    draw(path, title, &series, Some(limits), &phases(traj))
}

/// Draws a string's charge like [`trajectory_png`]: its worst and best cell, quantity by
/// quantity (see [`Trajectory::spread`]), and the string's current.
pub fn string_png(path: &Path, title: &str, traj: &Trajectory, limits: Limits) -> Result<()> {
    let (worst, best) = traj.spread();
    let series = [
        Series {
            label: "worst cell (max V, T; min SOC, plating)",
            samples: &worst,
        },
        Series {
            label: "best cell (min V, T; max SOC, plating)",
            samples: &best,
        },
    ];
    draw(path, title, &series, Some(limits), &phases(traj))
}

fn draw(
    path: &Path,
    title: &str,
    series: &[Series<'_>],
    limits: Option<Limits>,
    phases: &[(f64, f64, Bound)],
) -> Result<()> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (1200, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 26))?;
    let plating_limit = limits.and_then(|l| l.min_plating_overpotential_v);
    let t_end = series
        .iter()
        .filter_map(|s| s.samples.last())
        .map(|s| s.t_s / 60.0)
        .fold(1.0, f64::max);
    type Pick = fn(&Sample) -> f64;
    let mut quantities: Vec<Quantity<'_>> = vec![
        ("current (A)", |s| s.outputs.current_a, None),
        (
            "voltage (V)",
            |s| s.outputs.voltage_v,
            limits.map(|l| l.v_max),
        ),
        (
            "temperature (K)",
            |s| s.outputs.temp_k,
            limits.map(|l| l.t_max_k),
        ),
        ("SOC (-)", |s| s.outputs.soc, limits.map(|l| l.soc_target)),
    ];
    if plating_limit.is_some() {
        let plating: Pick = |s| s.outputs.plating_overpotential_v;
        quantities.insert(3, ("plating (V)", plating, plating_limit));
    }
    let last = quantities.len() - 1;
    let panels = root.split_evenly((quantities.len(), 1));
    for (k, (panel, quantity)) in panels.iter().zip(quantities).enumerate() {
        let place = Place {
            first: k == 0,
            last: k == last,
            t_end,
        };
        draw_panel(panel, place, quantity, series, phases)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// One quantity of a trajectory plot: its axis name, how to read it off a sample, and the
/// limit drawn as a dashed line.
type Quantity<'a> = (&'a str, fn(&Sample) -> f64, Option<f64>);

/// Where a panel sits in its figure: the first holds the series' legend, the last the time
/// axis and the phases' legend; both span `t_end` minutes.
#[derive(Clone, Copy)]
struct Place {
    first: bool,
    last: bool,
    t_end: f64,
}

/// Draws one quantity of every series into `panel`, over the shaded phases.
fn draw_panel(
    panel: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    Place { first, last, t_end }: Place,
    (name, pick, limit): Quantity<'_>,
    series: &[Series<'_>],
    phases: &[(f64, f64, Bound)],
) -> Result<()> {
    let values = series.iter().flat_map(|s| s.samples.iter().map(pick));
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if let Some(l) = limit {
        lo = lo.min(l);
        hi = hi.max(l);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    let mut chart = ChartBuilder::on(panel)
        .margin(8)
        .x_label_area_size(if last { 40 } else { 20 })
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
    // Shading first, so that the grid and the lines stay on top.
    for bound in Bound::ALL {
        let fill = phase_color(bound).filled();
        let rects: Vec<_> = phases
            .iter()
            .filter(|p| p.2 == bound)
            .map(|&(t0, t1, _)| Rectangle::new([(t0, lo - pad), (t1, hi + pad)], fill))
            .collect();
        if rects.is_empty() {
            continue;
        }
        let drawn = chart.draw_series(rects)?;
        // The phase legend goes on the SOC panel, whose upper left a charge leaves empty.
        if last {
            drawn
                .label(format!("limit: {}", bound.name()))
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], fill));
        }
    }
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(name)
        .label_style(("sans-serif", 15))
        .light_line_style(TRANSPARENT);
    if last {
        mesh.x_desc("time (min)");
    }
    mesh.draw()?;
    if let Some(l) = limit {
        chart.draw_series(DashedLineSeries::new(
            [(0.0, l), (t_end, l)],
            8,
            5,
            BLACK.mix(0.6).stroke_width(1),
        ))?;
    }
    for (i, s) in series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let line = LineSeries::new(
            s.samples.iter().map(|x| (x.t_s / 60.0, pick(x))),
            color.stroke_width(2),
        );
        let drawn = chart.draw_series(line)?;
        if first {
            drawn.label(s.label).legend(move |(x, y)| {
                PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
            });
        }
    }
    let legend = match (first && series.len() > 1, last && !phases.is_empty()) {
        (true, _) => Some(SeriesLabelPosition::MiddleRight),
        (_, true) => Some(SeriesLabelPosition::UpperLeft),
        _ => None,
    };
    if let Some(position) = legend {
        chart
            .configure_series_labels()
            .position(position)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
    }
    Ok(())
}

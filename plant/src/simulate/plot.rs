//! PNG plots of trajectories: current, voltage, temperature and SOC against time.

use super::protocols::{Bound, Limits, Sample, Trajectory};
use anyhow::{anyhow, Context, Result};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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

/// A tick label: integers without a decimal point (`2`, `500`), other values with what
/// they need (`0.35`, `4.2`).
pub fn tick_label(x: &f64) -> String {
    let rounded = (x * 1e6).round() / 1e6;
    if rounded == rounded.trunc() {
        format!("{}", rounded as i64)
    } else {
        let text = format!("{rounded:.6}");
        text.trim_end_matches('0').to_string()
    }
}

/// Tick positions over `lo..=hi`, 1, 2 or 5 times a power of ten apart, the fewest that
/// give at least `at_least` (and at least `min_step` apart: 1 for minutes and episodes).
pub fn ticks(lo: f64, hi: f64, at_least: usize, min_step: f64) -> Vec<f64> {
    let span = (hi - lo).max(f64::MIN_POSITIVE);
    let top = span.log10().ceil() as i32 + 1;
    let mut step = span.max(min_step);
    'steps: for e in (top - 12..=top).rev() {
        for m in [5.0, 2.0, 1.0] {
            let candidate = m * 10f64.powi(e);
            if candidate < min_step {
                break 'steps;
            }
            step = candidate;
            if span / candidate >= at_least as f64 {
                break 'steps;
            }
        }
    }
    let first = (lo / step - 1e-9).ceil();
    (0..)
        .map(|k| (first + k as f64) * step)
        .take_while(|&x| x <= hi + 1e-9 * step)
        .collect()
}

/// A linear axis with the ticks given (see [`ticks`]) rather than plotters' own, which put
/// minutes and episodes at 2.5 or 0.5 on short spans.
#[derive(Clone)]
pub struct TickedAxis {
    linear: RangedCoordf64,
    ticks: Vec<f64>,
}

impl TickedAxis {
    /// The axis over `range` with ticks at `ticks`.
    pub fn new(range: std::ops::Range<f64>, ticks: Vec<f64>) -> Self {
        Self {
            linear: range.into(),
            ticks,
        }
    }
}

impl Ranged for TickedAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.linear.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        self.ticks.clone()
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.linear.range()
    }
}

/// How a legend entry is drawn: the line of a series, or the patch of a shaded phase.
#[derive(Debug, Clone, Copy)]
pub enum Mark {
    /// A line in this colour.
    Line(RGBColor),
    /// A filled patch in this colour.
    Patch(RGBColor),
}

/// Legend entries in rows across a strip of a figure, outside the panels, so that a legend
/// never covers a curve.
pub struct Legend {
    rows: Vec<Vec<(String, Mark, u32)>>,
}

/// Height of one row of a [`Legend`], px.
const LEGEND_ROW_PX: u32 = 24;

impl Legend {
    /// Lays `entries` out in rows as wide as `area`.
    pub fn new(
        area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
        entries: Vec<(String, Mark)>,
    ) -> Result<Self> {
        let width = area.dim_in_pixel().0.saturating_sub(40);
        let font: TextStyle = ("sans-serif", 15).into();
        let mut rows: Vec<Vec<(String, Mark, u32)>> = vec![vec![]];
        let mut used = 0;
        for (label, mark) in entries {
            let (w, _) = area
                .estimate_text_size(&label, &font)
                .map_err(|e| anyhow!("{e:?}"))?;
            let entry = w + 50;
            if used + entry > width && used > 0 {
                rows.push(vec![]);
                used = 0;
            }
            used += entry;
            rows.last_mut().expect("a row").push((label, mark, entry));
        }
        rows.retain(|r| !r.is_empty());
        Ok(Self { rows })
    }

    /// Its height, px (0 without entries).
    pub fn height(&self) -> u32 {
        self.rows.len() as u32 * LEGEND_ROW_PX
    }

    /// Draws it into `strip`, each row centred.
    pub fn draw(
        &self,
        strip: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    ) -> Result<()> {
        let font = TextStyle::from(("sans-serif", 15)).pos(Pos::new(HPos::Left, VPos::Center));
        let full = strip.dim_in_pixel().0 as i32;
        for (k, row) in self.rows.iter().enumerate() {
            let y = k as i32 * LEGEND_ROW_PX as i32 + LEGEND_ROW_PX as i32 / 2;
            let total: i32 = row.iter().map(|e| e.2 as i32).sum();
            let mut x = (full - total) / 2;
            for (label, mark, width) in row {
                match *mark {
                    Mark::Line(c) => {
                        strip.draw(&PathElement::new([(x, y), (x + 28, y)], c.stroke_width(3)))?
                    }
                    Mark::Patch(c) => {
                        strip.draw(&Rectangle::new([(x, y - 7), (x + 28, y + 7)], c.filled()))?;
                        strip.draw(&Rectangle::new(
                            [(x, y - 7), (x + 28, y + 7)],
                            BLACK.mix(0.3),
                        ))?
                    }
                }
                strip.draw(&Text::new(label.clone(), (x + 36, y), font.clone()))?;
                x += *width as i32;
            }
        }
        Ok(())
    }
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
    let mut entries: Vec<(String, Mark)> = Vec::new();
    if series.len() > 1 {
        for (i, s) in series.iter().enumerate() {
            entries.push((s.label.to_string(), Mark::Line(COLORS[i % COLORS.len()])));
        }
    }
    for bound in Bound::ALL {
        if phases.iter().any(|p| p.2 == bound) {
            entries.push((
                format!("limit: {}", bound.name()),
                Mark::Patch(phase_color(bound)),
            ));
        }
    }
    let legend = Legend::new(&root, entries)?;
    let (strip, root) = root.split_vertically(legend.height());
    legend.draw(&strip)?;
    let plating_limit = limits.and_then(|l| l.min_plating_overpotential_v);
    let t_end = series
        .iter()
        .filter_map(|s| s.samples.last())
        .map(|s| s.t_s / 60.0)
        .fold(1.0, f64::max);
    let quantity = |name, pick: Pick, limit, held| Quantity {
        name,
        pick,
        limit,
        held,
    };
    let mut quantities: Vec<Quantity<'_>> = vec![
        // The plant holds each current over the step that ends at its sample.
        quantity("current (A)", |s| s.outputs.current_a, None, true),
        quantity(
            "voltage (V)",
            |s| s.outputs.voltage_v,
            limits.map(|l| l.v_max),
            false,
        ),
        quantity(
            "temperature (K)",
            |s| s.outputs.temp_k,
            limits.map(|l| l.t_max_k),
            false,
        ),
        quantity(
            "SOC (-)",
            |s| s.outputs.soc,
            limits.map(|l| l.soc_target),
            false,
        ),
    ];
    if plating_limit.is_some() {
        let plating: Pick = |s| s.outputs.plating_overpotential_v;
        quantities.insert(3, quantity("plating (V)", plating, plating_limit, false));
    }
    let last = quantities.len() - 1;
    let panels = root.split_evenly((quantities.len(), 1));
    for (k, (panel, quantity)) in panels.iter().zip(quantities).enumerate() {
        draw_panel(panel, k == last, t_end, quantity, series, phases)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// How a quantity is read off a sample.
type Pick = fn(&Sample) -> f64;

/// One quantity of a trajectory plot: its axis name, how to read it off a sample, the
/// limit drawn as a dashed line, and whether each value holds over the step up to its
/// sample (a current) rather than being the value at that instant.
struct Quantity<'a> {
    name: &'a str,
    pick: Pick,
    limit: Option<f64>,
    held: bool,
}

impl Quantity<'_> {
    /// The points to draw of `samples`, min against the value: at each sample, or for a
    /// held quantity as steps, each value from the previous sample's time to its own (the
    /// value at t = 0, before any step, is not one).
    fn points(&self, samples: &[Sample]) -> Vec<(f64, f64)> {
        let pick = self.pick;
        if !self.held {
            return samples.iter().map(|x| (x.t_s / 60.0, pick(x))).collect();
        }
        samples
            .windows(2)
            .flat_map(|w| {
                let v = pick(&w[1]);
                [(w[0].t_s / 60.0, v), (w[1].t_s / 60.0, v)]
            })
            .collect()
    }
}

/// Draws one quantity of every series into `panel` over `0..t_end` minutes (the time axis
/// named on the `last` panel), over the shaded phases.
fn draw_panel(
    panel: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    last: bool,
    t_end: f64,
    quantity: Quantity<'_>,
    series: &[Series<'_>],
    phases: &[(f64, f64, Bound)],
) -> Result<()> {
    let curves: Vec<Vec<(f64, f64)>> = series.iter().map(|s| quantity.points(s.samples)).collect();
    let values = curves.iter().flatten().map(|p| p.1);
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if let Some(l) = quantity.limit {
        lo = lo.min(l);
        hi = hi.max(l);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    let mut chart = ChartBuilder::on(panel)
        .margin(8)
        // Room for the last tick's label, centred on the right edge.
        .margin_right(24)
        .x_label_area_size(if last { 40 } else { 20 })
        .y_label_area_size(70)
        .build_cartesian_2d(
            TickedAxis::new(0.0..t_end, ticks(0.0, t_end, 8, 1.0)),
            (lo - pad)..(hi + pad),
        )?;
    // Shading first, so that the grid and the lines stay on top.
    for bound in Bound::ALL {
        let fill = phase_color(bound).filled();
        let rects: Vec<_> = phases
            .iter()
            .filter(|p| p.2 == bound)
            .map(|&(t0, t1, _)| Rectangle::new([(t0, lo - pad), (t1, hi + pad)], fill))
            .collect();
        chart.draw_series(rects)?;
    }
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(quantity.name)
        .label_style(("sans-serif", 15))
        .x_label_formatter(&tick_label)
        .y_label_formatter(&tick_label)
        .light_line_style(TRANSPARENT);
    if last {
        mesh.x_desc("time (min)");
    }
    mesh.draw()?;
    if let Some(l) = quantity.limit {
        chart.draw_series(DashedLineSeries::new(
            [(0.0, l), (t_end, l)],
            8,
            5,
            BLACK.mix(0.6).stroke_width(1),
        ))?;
    }
    for (i, points) in curves.into_iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart.draw_series(LineSeries::new(points, color.stroke_width(2)))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_labels_integral_where_they_can_be() {
        assert_eq!(
            ticks(0.0, 21.0, 8, 1.0),
            [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0]
        );
        assert_eq!(
            ticks(1.0, 3000.0, 5, 1.0),
            [500.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0]
        );
        // Never closer than the minimum step: three episodes get 1, 2, 3.
        assert_eq!(ticks(1.0, 3.0, 8, 1.0), [1.0, 2.0, 3.0]);
        assert_eq!(ticks(3.55, 4.25, 5, 0.0).len(), 7);
        assert_eq!(tick_label(&2.0), "2");
        assert_eq!(tick_label(&500.0), "500");
        assert_eq!(tick_label(&0.35), "0.35");
        assert_eq!(tick_label(&4.2), "4.2");
        assert_eq!(tick_label(&-5.0), "-5");
        assert_eq!(tick_label(&(0.1 + 0.2)), "0.3");
    }

    #[test]
    fn a_held_current_is_drawn_as_steps_from_the_first_step_on() {
        let sample = |t_s: f64, current_a: f64| Sample {
            t_s,
            outputs: battery_model::Outputs {
                current_a,
                ..Default::default()
            },
        };
        let samples = [sample(0.0, 0.0), sample(60.0, 110.0), sample(120.0, 90.0)];
        let current = Quantity {
            name: "current (A)",
            pick: |s| s.outputs.current_a,
            limit: None,
            held: true,
        };
        assert_eq!(
            current.points(&samples),
            [(0.0, 110.0), (1.0, 110.0), (1.0, 90.0), (2.0, 90.0)]
        );
    }
}

//! The benchmark's figure: capacity retention after the cycles against mean charge time,
//! one panel per ambient, every protocol with its 95 % intervals over cells.

use super::table::Row;
use super::BMS_SUFFIX;
use anyhow::Result;
use battery_plant::simulate::plot::ensure_font;
use plotters::prelude::*;
use std::path::Path;

/// The benchmark's figure file in a run directory.
pub const PARETO_FILE: &str = "pareto.png";

const CCCV: RGBColor = RGBColor(31, 119, 180);
const GOVERNOR: RGBColor = RGBColor(214, 39, 40);
const LEARNED: RGBColor = RGBColor(44, 160, 44);
const LEARNED_BMS: RGBColor = RGBColor(148, 103, 189);

/// Which family a row's protocol belongs to, and its colour.
fn family(row: &Row) -> (&'static str, RGBColor) {
    if row.protocol.ends_with(BMS_SUFFIX) {
        ("DDPG under the BMS's current limit", LEARNED_BMS)
    } else if row.is_learned() {
        ("DDPG (each seed; label: weight per A h)", LEARNED)
    } else if row.protocol.starts_with("cccv") {
        ("CC-CV", CCCV)
    } else {
        ("governor (label: plating margin)", GOVERNOR)
    }
}

/// A point's label: the C-rate, the plating margin or the weight.
fn label(row: &Row) -> String {
    let p = &row.protocol;
    p.strip_prefix("cccv-")
        .or_else(|| p.strip_prefix("governor-plating-"))
        .or_else(|| p.strip_prefix("ddpg-w"))
        .map(|l| l.trim_end_matches(BMS_SUFFIX))
        .unwrap_or("min-time")
        .to_string()
}

/// Draws `rows` (of every ambient) into `path`, `cycles` naming the y axis.
pub fn pareto_png(path: &Path, rows: &[Row], cycles: u32) -> Result<()> {
    ensure_font()?;
    let mut ambients: Vec<f64> = rows.iter().map(|r| r.ambient_k).collect();
    ambients.sort_by(|a, b| b.total_cmp(a));
    ambients.dedup();
    let width = 900 * ambients.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, 760)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &format!(
            "Charge time against capacity after {cycles} cycles (SOC 0.3 to 0.8; hollow: a limit broken)"
        ),
        ("sans-serif", 26),
    )?;
    let panels = root.split_evenly((1, ambients.len().max(1)));
    for (area, &k) in panels.iter().zip(&ambients) {
        let mine: Vec<&Row> = rows
            .iter()
            // A protocol that stopped early (a fault) has no life of N cycles to show.
            .filter(|r| r.ambient_k == k && r.mean_charge_time_s.is_finite() && r.stopped.is_none())
            .collect();
        draw_panel(area, k, &mine)?;
    }
    root.present()?;
    Ok(())
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    ambient_k: f64,
    rows: &[&Row],
) -> Result<()> {
    let minutes = |r: &Row| r.mean_charge_time_s / 60.0;
    let percent = |r: &Row| 100.0 * r.capacity_retention;
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for r in rows {
        let (dx, dy) = (r.charge_time_ci_s / 60.0, 100.0 * r.capacity_retention_ci);
        x0 = x0.min(minutes(r) - dx);
        x1 = x1.max(minutes(r) + dx);
        y0 = y0.min(percent(r) - dy);
        y1 = y1.max(percent(r) + dy);
    }
    if !(x0.is_finite() && y0.is_finite()) {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let (px, py) = (((x1 - x0) * 0.08).max(0.5), ((y1 - y0) * 0.1).max(0.01));
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("ambient {:.2} K ({:.0} °C)", ambient_k, ambient_k - 273.15),
            ("sans-serif", 22),
        )
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))?;
    chart
        .configure_mesh()
        .x_desc("mean charge time, min")
        .y_desc("capacity retention, %")
        .label_style(("sans-serif", 16))
        .draw()?;
    let mut legend_done = Vec::new();
    for fam in ["cccv", "governor"] {
        let mut line: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| !r.is_learned() && r.protocol.starts_with(fam))
            .map(|r| (minutes(r), percent(r)))
            .collect();
        line.sort_by(|a, b| a.0.total_cmp(&b.0));
        let color = if fam == "cccv" { CCCV } else { GOVERNOR };
        chart.draw_series(LineSeries::new(line, color.stroke_width(1)))?;
    }
    for r in rows {
        let (name, color) = family(r);
        let (x, y) = (minutes(r), percent(r));
        let (dx, dy) = (r.charge_time_ci_s / 60.0, 100.0 * r.capacity_retention_ci);
        chart.draw_series([
            PathElement::new(vec![(x, y - dy), (x, y + dy)], color.stroke_width(1)),
            PathElement::new(vec![(x - dx, y), (x + dx, y)], color.stroke_width(1)),
        ])?;
        let broke = r.max_voltage_violation_v > 1e-4
            || r.max_temp_violation_k > 1e-3
            || r.max_plating_violation_v > 1e-4
            || r.stopped.is_some();
        let marker = Circle::new(
            (x, y),
            5,
            if broke {
                color.stroke_width(2)
            } else {
                color.filled()
            },
        );
        let series = chart.draw_series([marker])?;
        if !legend_done.contains(&name) {
            legend_done.push(name);
            series
                .label(name)
                .legend(move |(lx, ly)| Circle::new((lx + 10, ly), 5, color.filled()));
        }
        chart.draw_series([Text::new(
            label(r),
            (x, y),
            ("sans-serif", 14).into_font().color(&color),
        )])?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .position(SeriesLabelPosition::LowerLeft)
        .draw()?;
    Ok(())
}

//! The life of cycled cells at a glance: capacity retention and resistance against cycle.

use super::plot::{ensure_font, tick_label};
use crate::cycle::CellLife;
use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;

/// Draws every cell's capacity retention (of its first cycle's) and resistance against the
/// cycle number, one line per cell (at most 16 drawn), into a PNG at `path`.
pub fn cycles_png(path: &Path, title: &str, lives: &[CellLife]) -> Result<()> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| anyhow!("{e}"))?;
    let panels = root.split_evenly((2, 1));
    let last_cycle = lives
        .iter()
        .filter_map(|l| l.cycles.last())
        .map(|r| r.cycle)
        .max()
        .unwrap_or(1)
        .max(2) as f64;
    type Pick = fn(&crate::cycle::CycleRecord, f64) -> f64;
    let series: [(&str, Pick); 2] = [
        ("capacity retention, -", |r, first| r.capacity_ah / first),
        ("resistance, mOhm", |r, _| r.resistance_ohm * 1e3),
    ];
    for (panel, (label, pick)) in panels.iter().zip(series) {
        let lines: Vec<Vec<(f64, f64)>> = lives
            .iter()
            .take(16)
            .filter_map(|l| {
                let first = l.cycles.first()?.capacity_ah;
                Some(
                    l.cycles
                        .iter()
                        .map(|r| (r.cycle as f64, pick(r, first)))
                        .filter(|(_, y)| y.is_finite())
                        .collect(),
                )
            })
            .collect();
        let (lo, hi) = lines
            .iter()
            .flatten()
            .fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                (lo.min(p.1), hi.max(p.1))
            });
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (0.0, 1.0) };
        let pad = ((hi - lo) * 0.05).max(1e-6 * hi.abs().max(1e-3));
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(1.0..last_cycle, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("cycle")
            .y_desc(label)
            .x_label_formatter(&|x| format!("{}", x.round() as i64))
            .y_label_formatter(&tick_label)
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (k, line) in lines.into_iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(line, color.stroke_width(2)))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

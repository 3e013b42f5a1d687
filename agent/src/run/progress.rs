//! A one-line progress display of a training run on stderr.

use crate::run::records::EpisodeRow;
use std::time::Instant;

/// A one-line progress display on stderr: episodes, latest returns, charge time, ETA.
pub struct Progress {
    total: usize,
    enabled: bool,
    started: Instant,
    last: std::cell::Cell<Instant>,
}

impl Progress {
    /// A display of `total` episodes, drawn only when `enabled`.
    pub fn new(total: usize, enabled: bool) -> Self {
        Self {
            total,
            enabled,
            started: Instant::now(),
            last: std::cell::Cell::new(Instant::now()),
        }
    }

    /// Shows the episode of `row`, at most every half second and at the last episode.
    pub fn show(&self, row: &EpisodeRow) {
        if !self.enabled
            || (self.last.get().elapsed().as_millis() < 500 && row.episode < self.total)
        {
            return;
        }
        self.last.set(Instant::now());
        let frac = row.episode as f64 / self.total as f64;
        let elapsed = self.started.elapsed().as_secs_f64();
        let eta = if frac > 0.0 {
            elapsed * (1.0 - frac) / frac
        } else {
            0.0
        };
        let width = 30;
        let filled = (frac * width as f64) as usize;
        eprint!(
            "\r[{}{}] {}/{} ep | train {:7.2} | test {:7.2} | charge {:5.1} min | ETA {:4.0} s ",
            "#".repeat(filled),
            " ".repeat(width - filled.min(width)),
            row.episode,
            self.total,
            row.train_return,
            row.test_return,
            row.charge_time_s / 60.0,
            eta
        );
    }

    /// Ends the line.
    pub fn finish(&self) {
        if self.enabled {
            eprintln!();
        }
    }
}

//! Where a pack's randomness comes from: the streams, and the starts, ambients and
//! cell-to-cell spread drawn from them.

use super::InvalidRequest;
use crate::config::{CellStart, InitialSpec, PackConfig, Start};
use battery_model::{Ageing, CellConfig};
use rand::{rngs::StdRng, Rng, SeedableRng};

/// Where a pack's random draws (starts, ambients, spread) and its observation noise come
/// from: one stream of draws and one of noise for the whole pack, both from its seed (what
/// a unit draws then depends on the units before it); or, with per-cell streams, a stream
/// of each per unit, keyed by the seed and the global index of the unit's first cell (see
/// `PackConfig::first_cell_index`).
#[derive(Debug)]
pub(super) struct Draws {
    draws: Vec<StdRng>,
    noise: Vec<StdRng>,
}

impl Draws {
    /// The streams `config` asks for.
    pub(super) fn new(config: &PackConfig) -> Self {
        match config.first_cell_index {
            None => Self {
                draws: vec![StdRng::seed_from_u64(config.seed)],
                noise: vec![StdRng::seed_from_u64(config.seed ^ 0x9e37_79b9_7f4a_7c15)],
            },
            Some(first) => {
                let s = config.cells_per_unit() as u64;
                let streams = |purpose: u64| {
                    (0..config.num_units() as u64)
                        .map(|u| cell_stream(config.seed, first + u * s, purpose))
                        .collect()
                };
                Self {
                    draws: streams(0),
                    noise: streams(1),
                }
            }
        }
    }

    /// The stream unit `u` draws its starts, ambient and spread from.
    pub(super) fn draws(&mut self, u: usize) -> &mut StdRng {
        unit_stream(&mut self.draws, u)
    }

    /// The stream of unit `u`'s observation noise.
    pub(super) fn noise(&mut self, u: usize) -> &mut StdRng {
        unit_stream(&mut self.noise, u)
    }
}

/// Unit `u`'s stream: the only one, or its own.
fn unit_stream(streams: &mut [StdRng], u: usize) -> &mut StdRng {
    let k = if streams.len() == 1 { 0 } else { u };
    &mut streams[k]
}

/// The stream of global cell `cell` for `purpose` (0: draws, 1: noise): a ChaCha key made
/// of the three numbers, so that no two (seed, cell, purpose) share a stream.
fn cell_stream(seed: u64, cell: u64, purpose: u64) -> StdRng {
    let mut key = [0u8; 32];
    for (chunk, x) in key.chunks_exact_mut(8).zip([seed, cell, purpose]) {
        chunk.copy_from_slice(&x.to_le_bytes());
    }
    StdRng::from_seed(key)
}

/// The ageing of cell `i`: its configured entry plus the random spread.
pub(super) fn cell_ageing(config: &PackConfig, i: usize, rng: &mut StdRng) -> Ageing {
    let mut a = match config.ageing.len() {
        0 => Ageing::default(),
        1 => config.ageing[0],
        _ => config.ageing[i],
    };
    let v = config.variation;
    let mut spread = |half: f64| {
        if half > 0.0 {
            rng.gen_range(-half..=half)
        } else {
            0.0
        }
    };
    a.diffusivity_scale *= 1.0 + spread(v.diffusivity_scale_spread);
    a.heat_generation_factor *= 1.0 + spread(v.heat_generation_spread);
    a.film_resistance_n_ohm_m2 =
        (a.film_resistance_n_ohm_m2 + spread(v.film_resistance_spread_ohm_m2)).max(0.0);
    a.film_resistance_p_ohm_m2 =
        (a.film_resistance_p_ohm_m2 + spread(v.film_resistance_spread_ohm_m2)).max(0.0);
    a
}

/// A uniform draw from [lo, hi] (no draw when the range is a point).
fn uniform(lo: f64, hi: f64, rng: &mut StdRng) -> f64 {
    if hi > lo {
        rng.gen_range(lo..=hi)
    } else {
        lo
    }
}

/// A unit's ambient temperature for a new episode: drawn from the pack's range, if any, K.
pub(super) fn draw_ambient(config: &PackConfig, rng: &mut StdRng) -> f64 {
    match config.ambient_temp_k_range {
        Some((lo, hi)) => uniform(lo, hi, rng),
        None => config.ambient_temp_k,
    }
}

/// The initial SOC and temperature of each cell of unit `u` (whose cells have `cells`
/// configurations). Fixed starts are looked up per cell (or per string, when there is one
/// per string); a random start is drawn once per unit, so that a string starts balanced and
/// its spread comes from its cells. With no start temperature a cell starts at its ambient.
pub(super) fn draw_starts(
    config: &PackConfig,
    spec: &InitialSpec,
    u: usize,
    cells: &[CellConfig],
    rng: &mut StdRng,
) -> Result<Vec<(f64, f64)>, InvalidRequest> {
    let first = u * cells.len();
    let drawn = match spec {
        InitialSpec::Fixed(_) => None,
        InitialSpec::Random { start, temp_k } => {
            let s = match *start {
                (Start::Soc(a), Start::Soc(b)) => Start::Soc(uniform(a, b, rng)),
                (Start::OcvV(a), Start::OcvV(b)) => Start::OcvV(uniform(a, b, rng)),
                _ => {
                    return Err(InvalidRequest(
                        "initial.random needs a soc or an ocv_v range".into(),
                    ))
                }
            };
            let ambient = cells[0].ambient_temp_k;
            Some((s, temp_k.map_or(ambient, |(lo, hi)| uniform(lo, hi, rng))))
        }
    };
    cells
        .iter()
        .enumerate()
        .map(|(k, cell)| {
            let i = first + k;
            let (start, temp_k) = drawn.unwrap_or_else(|| {
                let InitialSpec::Fixed(starts) = spec else {
                    unreachable!("random starts are drawn above")
                };
                let c: CellStart = match starts.len() {
                    1 => starts[0],
                    n if n == config.num_cells => starts[i],
                    _ => starts[u],
                };
                (c.start, c.temp_k.unwrap_or(cell.ambient_temp_k))
            });
            let soc = match start {
                Start::Soc(s) => s,
                Start::OcvV(v) => config
                    .model
                    .soc_at_ocv(v, &cell.ageing)
                    .map_err(|e| InvalidRequest(format!("cell {i}: {e}")))?,
            };
            Ok((soc, temp_k))
        })
        .collect()
}

//! The pack requests of a run: its training pack, its evaluation set and packs, and the
//! initial conditions and ambients they start from.

use crate::config::{aged_cell, CellPreset, TrainConfig};
use battery_proto::v1 as pb;
use rand::{rngs::StdRng, SeedableRng};

/// The pack request of a run: `cells` units (cells, or strings of `cfg.series` cells) of
/// the configured preset, spread, limits and observation; `ambient` is the random ambient
/// range (training) or a fixed ambient, K.
pub fn pack_request(
    cfg: &TrainConfig,
    cells: u32,
    initial: pb::InitialConditions,
    auto_reset: bool,
    seed: u64,
    ambient: Ambient,
) -> pb::CreatePackRequest {
    let (ambient_temp_k, ambient_temp_k_range) = match ambient {
        Ambient::Default => (None, None),
        Ambient::Fixed(k) => (Some(k), None),
        Ambient::Random([min, max]) => (None, Some(pb::Range { min, max })),
    };
    pb::CreatePackRequest {
        parameters: cfg.pack_parameters(),
        model_form: cfg.pack_model_form() as i32,
        ambient_temp_k,
        ambient_temp_k_range,
        observe_ambient: cfg.observe_ambient(),
        observe_capacity: cfg.observe_capacity(),
        constraints: (cfg.plating_limit_v.is_some() || cfg.bms_current_limit).then(|| {
            pb::Constraints {
                min_plating_overpotential_v: cfg.plating_limit_v,
                bms_current_limit: cfg.bms_current_limit,
                ..Default::default()
            }
        }),
        reward: (cfg.plating_limit_v.is_some() || cfg.lifetime.is_some()).then(|| {
            pb::RewardWeights {
                plating_weight_per_v: cfg.plating_limit_v.map(|_| cfg.plating_weight_per_v),
                lithium_loss_weight_per_ah: cfg
                    .lifetime
                    .as_ref()
                    .map(|l| l.lithium_loss_weight_per_ah),
                ..Default::default()
            }
        }),
        // Checked when the configuration was loaded (`TrainConfig::validate`).
        degradation: cfg.lifetime.as_ref().and_then(|l| l.degradation().ok()),
        num_cells: cells * cfg.cells_per_unit(),
        topology: (cfg.series > 0).then(|| pb::Topology {
            cells_per_string: cfg.series,
            ..Default::default()
        }),
        variation: Some(pb::CellVariation {
            diffusivity_scale_spread: cfg.diffusivity_spread,
            heat_generation_spread: cfg.heat_spread,
            film_resistance_spread_ohm_m2: cfg.film_resistance_spread_ohm_m2,
        }),
        initial: Some(initial),
        ageing: match cfg.cell {
            CellPreset::Fresh => vec![],
            CellPreset::Aged => vec![aged_cell()],
        },
        control_step_s: Some(cfg.control_step_s),
        observation: cfg.obs.proto() as i32,
        auto_reset,
        seed,
        ..Default::default()
    }
}

/// The training pack's request: every training unit, auto-reset, drawing its starts as the
/// authors do (or, over an ambient range, each cell at its random ambient); per-cell random
/// streams with `cell_streams`.
pub fn training_pack(cfg: &TrainConfig) -> pb::CreatePackRequest {
    // Over an ambient range each cell starts at its ambient; otherwise at the authors' T0.
    let (initial, ambient) = match cfg.ambient_k_range {
        Some(range) => (random_ocv_initial(None), Ambient::Random(range)),
        None => (random_ocv_initial(Some(AUTHORS_T0_K)), Ambient::Default),
    };
    pb::CreatePackRequest {
        first_cell_index: cfg.cell_streams.then_some(0),
        ..pack_request(cfg, cfg.cells, initial, true, cfg.seed, ambient)
    }
}

/// The ambient temperature of a pack.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ambient {
    /// The plant's default (25 °C).
    Default,
    /// One ambient for every cell, K.
    Fixed(f64),
    /// Drawn per cell and episode from `[min, max]`, K.
    Random([f64; 2]),
}

impl Ambient {
    /// The ambient, K (the range's midpoint for a random one).
    pub fn temp_k(self) -> f64 {
        match self {
            Ambient::Default => battery_plant::config::DEFAULT_AMBIENT_K,
            Ambient::Fixed(k) => k,
            Ambient::Random([min, max]) => 0.5 * (min + max),
        }
    }
}

/// One start of the evaluation set: a relaxed cell at `ocv_v` and `temp_k`, under `ambient`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalCell {
    /// Open-circuit voltage, V.
    pub ocv_v: f64,
    /// Initial temperature, K.
    pub temp_k: f64,
    /// The cell's ambient.
    pub ambient: Ambient,
}

/// The fixed evaluation set: the validation start at the plant's ambient, then the held-out
/// starts. Without an ambient range: `eval_random_cells` starts drawn once from the seed, as
/// in training (OCV and temperature uniform in the authors' ranges), under the plant's
/// ambient. Over an ambient range, so that the policy is selected over the starts it trains
/// on: the grid of `eval_random_cells` ambients by as many OCVs, the midpoints of that many
/// equal parts of the ambient range and of the authors' OCV range (see [`midpoints`]), each
/// cell at its ambient as in training; ambient by ambient, OCV by OCV.
pub fn evaluation_starts(cfg: &TrainConfig) -> Vec<EvalCell> {
    use rand::Rng;
    let n = cfg.eval_random_cells;
    let (ocv_lo, ocv_hi) = AUTHORS_OCV_V;
    let mut starts = vec![EvalCell {
        ocv_v: cfg.validation_ocv_v,
        temp_k: cfg.validation_temp_k,
        ambient: Ambient::Default,
    }];
    match cfg.ambient_k_range {
        None => {
            let mut rng = StdRng::seed_from_u64(cfg.seed ^ 0xe7a1);
            let (t_lo, t_hi) = AUTHORS_T0_K;
            starts.extend((0..n).map(|_| EvalCell {
                ocv_v: rng.gen_range(ocv_lo..=ocv_hi),
                temp_k: rng.gen_range(t_lo..=t_hi),
                ambient: Ambient::Default,
            }));
        }
        Some(range) => {
            let ocvs_v = midpoints([ocv_lo, ocv_hi], n);
            for ambient_k in midpoints(range, n) {
                starts.extend(ocvs_v.iter().map(|&ocv_v| EvalCell {
                    ocv_v,
                    temp_k: ambient_k,
                    ambient: Ambient::Fixed(ambient_k),
                }));
            }
        }
    }
    starts
}

/// The midpoints of `n` equal parts of `[min, max]` (for 10-40 °C and 4 parts: 13.75,
/// 21.25, 28.75 and 36.25 °C; for 3.5-3.7 V: 3.525, 3.575, 3.625 and 3.675 V).
pub fn midpoints([min, max]: [f64; 2], n: usize) -> Vec<f64> {
    let width = (max - min) / n as f64;
    (0..n).map(|k| min + (k as f64 + 0.5) * width).collect()
}

/// The evaluation packs of a run: one per run of consecutive evaluation starts that share
/// an ambient (a pack has one fixed ambient), in the order of the starts. Without an
/// ambient range that is one pack of every start.
pub fn evaluation_packs(cfg: &TrainConfig) -> Vec<pb::CreatePackRequest> {
    evaluation_starts(cfg)
        .chunk_by(|a, b| a.ambient == b.ambient)
        .map(|cells| {
            let starts: Vec<(f64, f64)> = cells.iter().map(|c| (c.ocv_v, c.temp_k)).collect();
            pack_request(
                cfg,
                cells.len() as u32,
                fixed_initial(&starts),
                false,
                cfg.seed,
                cells[0].ambient,
            )
        })
        .collect()
}

/// Initial conditions drawn as in the authors' training: OCV ~ U(3.5, 3.7) V and, with
/// `temp_k` (the authors': U(298, 305) K), the start temperature; without it each cell
/// starts at its ambient.
pub fn random_ocv_initial(temp_k: Option<(f64, f64)>) -> pb::InitialConditions {
    pb::InitialConditions {
        kind: Some(pb::initial_conditions::Kind::Random(pb::RandomInitial {
            start: Some(pb::random_initial::Start::OcvV(pb::Range {
                min: AUTHORS_OCV_V.0,
                max: AUTHORS_OCV_V.1,
            })),
            temp_k: temp_k.map(|(min, max)| pb::Range { min, max }),
        })),
    }
}

/// The authors' start open-circuit voltages, V.
pub const AUTHORS_OCV_V: (f64, f64) = (3.5, 3.7);

/// The authors' start temperatures, K.
pub const AUTHORS_T0_K: (f64, f64) = (298.0, 305.0);

/// Fixed initial conditions, one `(ocv_v, temp_k)` per cell.
pub fn fixed_initial(cells: &[(f64, f64)]) -> pb::InitialConditions {
    pb::InitialConditions {
        kind: Some(pb::initial_conditions::Kind::Fixed(pb::FixedInitial {
            cells: cells
                .iter()
                .map(|&(v, t)| pb::CellInitial {
                    start: Some(pb::cell_initial::Start::OcvV(v)),
                    temp_k: Some(t),
                })
                .collect(),
        })),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::Rng;

    pub(crate) fn cfg(ambient_k_range: Option<[f64; 2]>) -> TrainConfig {
        TrainConfig {
            seed: 3,
            ambient_k_range,
            plating_limit_v: ambient_k_range.map(|_| 0.0),
            ..TrainConfig::default()
        }
    }

    #[test]
    fn without_an_ambient_range_the_evaluation_set_is_the_one_pack_it_always_was() {
        let cfg = cfg(None);
        // The set as it was built before ambients were spread: (OCV, T) drawn in this order.
        let mut rng = StdRng::seed_from_u64(cfg.seed ^ 0xe7a1);
        let mut before = vec![(cfg.validation_ocv_v, cfg.validation_temp_k)];
        before.extend(
            (0..cfg.eval_random_cells)
                .map(|_| (rng.gen_range(3.5..=3.7), rng.gen_range(298.0..=305.0))),
        );
        let starts = evaluation_starts(&cfg);
        assert_eq!(starts.len(), 1 + cfg.eval_random_cells);
        for (cell, &(ocv_v, temp_k)) in starts.iter().zip(&before) {
            assert_eq!((cell.ocv_v, cell.temp_k), (ocv_v, temp_k));
            assert_eq!(cell.ambient, Ambient::Default);
        }
        let expected = pack_request(
            &cfg,
            before.len() as u32,
            fixed_initial(&before),
            false,
            cfg.seed,
            Ambient::Default,
        );
        assert_eq!(evaluation_packs(&cfg), vec![expected]);
    }

    #[test]
    fn over_an_ambient_range_the_held_out_starts_are_a_grid_over_the_training_starts() {
        let range = [283.15, 313.15];
        let ambients_k = midpoints(range, 4);
        for (k, c) in ambients_k.iter().zip([13.75, 21.25, 28.75, 36.25]) {
            assert!((k - 273.15 - c).abs() < 1e-9, "{ambients_k:?}");
        }
        let ocvs_v = midpoints([3.5, 3.7], 4);
        for (v, expected) in ocvs_v.iter().zip([3.525, 3.575, 3.625, 3.675]) {
            assert!((v - expected).abs() < 1e-12, "{ocvs_v:?}");
        }
        let (plain, grid) = (
            evaluation_starts(&cfg(None)),
            evaluation_starts(&cfg(Some(range))),
        );
        // The validation start stays where it was; then every OCV at every ambient, each
        // cell starting at its ambient as in training.
        assert_eq!(grid[0], plain[0]);
        assert_eq!(grid.len(), 1 + 16);
        for (j, cell) in grid[1..].iter().enumerate() {
            let (k, v) = (ambients_k[j / 4], ocvs_v[j % 4]);
            assert_eq!(
                *cell,
                EvalCell {
                    ocv_v: v,
                    temp_k: k,
                    ambient: Ambient::Fixed(k)
                }
            );
        }
        // One pack per ambient, in order: the validation's at the plant's, then 4 cells each.
        let packs = evaluation_packs(&cfg(Some(range)));
        assert_eq!(packs.len(), 5);
        assert_eq!((packs[0].num_cells, packs[0].ambient_temp_k), (1, None));
        for (pack, &k) in packs[1..].iter().zip(&ambients_k) {
            assert_eq!((pack.num_cells, pack.ambient_temp_k), (4, Some(k)));
            assert!(pack.ambient_temp_k_range.is_none() && pack.observe_ambient);
            assert!(
                pack.constraints.is_some(),
                "the plating limit holds in every pack"
            );
        }
    }

    #[test]
    fn the_bms_current_limit_reaches_every_pack_the_run_charges() {
        let mut limited = cfg(None);
        limited.bms_current_limit = true;
        let packs = std::iter::once(training_pack(&limited)).chain(evaluation_packs(&limited));
        for pack in packs {
            let c = pack.constraints.expect("constraints");
            assert!(c.bms_current_limit && c.min_plating_overpotential_v.is_none());
        }
        assert!(training_pack(&cfg(None)).constraints.is_none());
    }
}

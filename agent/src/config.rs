//! Every setting of a training run in one place, with its default; loadable from TOML and
//! recorded in the run directory.

use crate::ddpg::learner::LearnerConfig;
use crate::ddpg::noise::NoiseConfig;
use battery_proto::v1 as pb;
use serde::{Deserialize, Serialize};

/// Which observation the agent learns from (the server's observation modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum ObsMode {
    /// SOC and temperature (the paper's simplified state).
    Reduced,
    /// SOC, voltage and temperature.
    Outputs,
    /// All 61 model states (the paper's full state).
    Full,
}

impl ObsMode {
    /// The protocol's value.
    pub fn proto(self) -> pb::ObservationMode {
        match self {
            Self::Reduced => pb::ObservationMode::Reduced,
            Self::Outputs => pb::ObservationMode::Outputs,
            Self::Full => pb::ObservationMode::Full,
        }
    }
}

/// The cell the agent charges: fresh, or the `aged` preset of the ageing study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum CellPreset {
    /// The nominal nmc-pouch cell.
    Fresh,
    /// Film resistance and heat generation raised (see [`aged_cell`]).
    Aged,
}

/// The `aged` preset: film resistance 0.02 Ohm m^2 on each electrode and heat generation
/// x2.5. `R_f / (a L A)` is 0.38 mOhm for the anode (a L A = 53.1 m^2) and 0.78 mOhm for
/// the cathode (25.6 m^2): +129 mV at 1.8C. The paper's 1e-4 Ohm m^2 changes this model's
/// voltage by 0.6 mV at 1.8C, too little to make a fresh policy break a constraint.
pub fn aged_cell() -> pb::Ageing {
    pb::Ageing {
        film_resistance_n_ohm_m2: 0.02,
        film_resistance_p_ohm_m2: 0.02,
        heat_generation_factor: Some(2.5),
        ..Default::default()
    }
}

/// A training run's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Observation mode.
    pub obs: ObsMode,
    /// Training episodes (completed cell episodes, summed over the pack).
    pub episodes: usize,
    /// Cells stepped in lock-step, each its own episode.
    pub cells: u32,
    /// Seed of everything random: networks, noise, replay sampling, initial conditions.
    pub seed: u64,
    /// Control step, s.
    pub control_step_s: f64,
    /// Cell preset.
    pub cell: CellPreset,
    /// Network and optimiser settings.
    pub learner: LearnerConfig,
    /// Exploration noise.
    pub noise: NoiseConfig,
    /// Replay memory size, transitions.
    pub replay_capacity: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Gradient updates per transition collected.
    pub updates_per_transition: usize,
    /// Evaluate without noise after every this many training episodes.
    pub eval_every: usize,
    /// Random initial conditions in the fixed evaluation set, besides the validation one.
    pub eval_random_cells: usize,
    /// Write a resume checkpoint (everything `--resume` needs to go on exactly, replay
    /// buffer included) after every this many training episodes; see docs/resilience.md.
    pub checkpoint_every: usize,
    /// Validation start: open-circuit voltage, V.
    pub validation_ocv_v: f64,
    /// Validation start: temperature, K (27 °C).
    pub validation_temp_k: f64,
    /// Lower limit on the lithium-plating overpotential, V (unset: not enforced).
    pub plating_limit_v: Option<f64>,
    /// Reward per volt below the plating limit (the authors' plating variant: -100).
    pub plating_weight_per_v: f64,
    /// Whether every pack the run charges cuts each step's current to what keeps the
    /// limits (the plant's BMS current limit), in training and in evaluation.
    pub bms_current_limit: bool,
    /// Per-episode random ambient range, K: training cells start at their ambient, and
    /// the ambient is observed (as a BMS measures it).
    pub ambient_k_range: Option<[f64; 2]>,
    /// Cells per series string (0: independent cells). With S >= 1 every one of `cells` is
    /// a string of S cells carrying one current, the policy observes the string's BMS view
    /// (see `plant::env::Observer`), and the reward and the episode follow its worst cell.
    pub series: u32,
    /// Relative half-width of the cells' solid-diffusivity spread (0.05 = +-5 %).
    pub diffusivity_spread: f64,
    /// Relative half-width of the cells' heat-generation spread.
    pub heat_spread: f64,
    /// Half-width of the cells' film-resistance spread (both electrodes), Ohm m^2.
    pub film_resistance_spread_ohm_m2: f64,
    /// Per-cell random streams for the training cells (the plant's `first_cell_index`):
    /// each cell draws its starts, ambients and spread from a stream of its own, so that
    /// the run is the same on one server or with its cells split across several (which
    /// turns this on). Off: one stream for the pack, the draws of runs before it existed.
    pub cell_streams: bool,
    /// With `--init-from`: the replay memory starts with that run's transitions (from its
    /// last resume checkpoint) instead of empty. Off: the study's adaptation runs start
    /// empty; keeping the fresh cell's transitions was measured (docs/adaptation-variants.md)
    /// and gave voltage violations on the aged cell.
    pub init_replay: bool,
    /// How the study's adaptation runs (the aged cell, trained on from each fresh policy)
    /// differ from the fresh run they start from.
    pub adaptation: Adaptation,
    /// Write TensorBoard event files into `RUN/tensorboard/` (the columns of `metrics.csv`
    /// and each evaluation interval's costs; see `run/tensorboard.rs`).
    pub tensorboard: bool,
    /// The cell's parameter file: BPX JSON (`.json`) or the project's TOML, sent whole with
    /// every pack request and read by the agent's own copy of the model (the governor, the
    /// full observation's layout). Unset: the plant's built-in nmc-pouch.
    pub params: Option<std::path::PathBuf>,
    /// The form of the model's output equations (`paper` or `pybamm-spme`), for the
    /// plant's packs and the agent's own model. Unset: the parameter set's own.
    pub model_form: Option<String>,
    /// The text of `params`, read when the configuration is loaded ([`TrainConfig::load_cell`]).
    #[serde(skip)]
    pub cell_file: Option<String>,
    /// Cells that age as they are charged, and the reward's price on the lithium each step
    /// takes. Unset: cells as the parameter set makes them (the built-in set's do not age).
    pub lifetime: Option<Lifetime>,
}

/// The plant's side reactions for a run (docs/ageing.md, "In the plant").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lifetime {
    /// SEI law: `reaction-limited`, `solvent-diffusion-limited` or `none`.
    pub sei: String,
    /// Plating law: `partially-reversible`, `irreversible` or `none`.
    pub plating: String,
    /// Multiplier on the side reactions' rates (1: physics).
    pub acceleration: f64,
    /// What the training pack's auto-reset does to a cell: `cycle` (the plant rests it,
    /// discharges it to the next start and rests it: the cell lives through its cycles),
    /// `keep` (relaxed at the next start, its age kept) or `fresh`.
    pub on_reset: String,
    /// Reward per A h of cyclable lithium a step takes (<= 0).
    pub lithium_loss_weight_per_ah: f64,
    /// The policy observes each cell's capacity (the plant's `observe_capacity`), as a BMS
    /// estimates it.
    pub observe_capacity: bool,
}

impl Default for Lifetime {
    fn default() -> Self {
        Self {
            sei: "reaction-limited".into(),
            plating: "partially-reversible".into(),
            acceleration: 1.0,
            on_reset: "cycle".into(),
            lithium_loss_weight_per_ah: 0.0,
            observe_capacity: false,
        }
    }
}

impl Lifetime {
    /// The pack option, its names checked.
    pub fn degradation(&self) -> anyhow::Result<pb::Degradation> {
        use battery_model::degradation::{PlatingLaw, SeiLaw};
        use battery_plant::{convert, AgeOnReset};
        let unknown = |what: &str, name: &str, all: Vec<&str>| {
            anyhow::anyhow!("lifetime.{what} `{name}` is not one of {}", all.join(", "))
        };
        fn names<T>(all: &[(T, &'static str)]) -> Vec<&'static str> {
            all.iter().map(|(_, n)| *n).collect()
        }
        let sei = SeiLaw::named(&self.sei)
            .ok_or_else(|| unknown("sei", &self.sei, names(SeiLaw::NAMES)))?;
        let plating = PlatingLaw::named(&self.plating)
            .ok_or_else(|| unknown("plating", &self.plating, names(PlatingLaw::NAMES)))?;
        let on_reset = match self.on_reset.as_str() {
            "fresh" => AgeOnReset::Fresh,
            "keep" => AgeOnReset::Keep,
            "cycle" => AgeOnReset::Cycle,
            other => return Err(unknown("on_reset", other, vec!["fresh", "keep", "cycle"])),
        };
        Ok(pb::Degradation {
            sei: convert::sei_law_value(sei) as i32,
            plating: convert::plating_law_value(plating) as i32,
            acceleration: Some(self.acceleration),
            on_reset: convert::age_on_reset_value(on_reset) as i32,
            ..Default::default()
        })
    }
}

/// The settings of the study's adaptation runs that differ from the fresh runs' (which
/// keep the paper's); measured in docs/adaptation-variants.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Adaptation {
    /// Gradient updates per transition collected on the aged cell: 2, not the paper's 1.
    /// With 1, 2 of 10 seeds were still improving at the end of the 1500 episodes and
    /// missed 1.25x the aged governor; with 2 all 10 met it. The replay memory never wraps
    /// in that budget, so the aged cell's transitions are learnt from twice as often.
    pub updates_per_transition: usize,
    /// Exploration noise on the aged cell: Gaussian std 0.2 (clip 0.3), not the paper's
    /// 0.1. The fresh policy overheats the aged cell, the actor retreats to no current,
    /// and there a critic fitted to those first transitions can keep dQ/da negative for
    /// the whole run; with std 0.1 one seed in ten stayed there for 1480 episodes.
    pub noise: NoiseConfig,
}

impl Default for Adaptation {
    fn default() -> Self {
        Self {
            updates_per_transition: 2,
            noise: NoiseConfig::Gaussian {
                std: 0.2,
                clip: 0.3,
            },
        }
    }
}

/// The file of a run directory (and of its `policy/` and checkpoints) that records the
/// configuration that trained its networks.
pub const CONFIG_FILE: &str = "config.toml";

impl TrainConfig {
    /// The settings in TOML file `path` (every field optional, defaults for the rest); a
    /// file that does not parse is refused in one line, with the place and the reason.
    pub fn from_file(path: &std::path::Path) -> anyhow::Result<Self> {
        use anyhow::Context as _;
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        toml::from_str(&text).map_err(|e| {
            let at = e.span().map_or(String::new(), |span| {
                let before = &text[..span.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.len() - before.rfind('\n').map_or(0, |k| k + 1) + 1;
                format!(" (line {line}, column {column})")
            });
            let message = e.message().trim().replace('\n', " ");
            anyhow::anyhow!("bad config {}{at}: {message}", path.display())
        })
    }

    /// Reads the `params` file into `cell_file`, so that every pack request carries it.
    pub fn load_cell(&mut self) -> anyhow::Result<()> {
        use anyhow::Context as _;
        self.cell_file = match &self.params {
            Some(p) => Some(
                std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read --params {}", p.display()))?,
            ),
            None => None,
        };
        Ok(())
    }

    /// Whether `params` is a BPX file (by its name, as `battery-sim --params` decides).
    fn params_are_bpx(&self) -> bool {
        self.params.as_ref().is_some_and(|p| {
            p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("json"))
        })
    }

    /// The parameters a pack request carries: the `params` file whole, or none (the
    /// plant's built-in set).
    pub fn pack_parameters(&self) -> Option<pb::create_pack_request::Parameters> {
        use pb::create_pack_request::Parameters;
        let text = self.cell_file.clone()?;
        Some(match self.params_are_bpx() {
            true => Parameters::ParametersBpxJson(text),
            false => Parameters::ParametersToml(text),
        })
    }

    /// The model form a pack request asks for (unspecified: the set's own).
    pub fn pack_model_form(&self) -> pb::ModelForm {
        match self.model_form.as_deref() {
            Some("paper") => pb::ModelForm::Paper,
            Some("pybamm-spme") => pb::ModelForm::PybammSpme,
            _ => pb::ModelForm::Unspecified,
        }
    }

    /// The agent's own copy of the cell the plant runs: the `params` file (nmc-pouch
    /// without one) in `model_form`, on the form's grid, as the plant builds it.
    pub fn cell_model(&self) -> anyhow::Result<battery_model::Model> {
        use battery_model::{forms::ModelForm, Grid, Model, ParameterSet};
        let mut set = match (&self.cell_file, &self.params) {
            (Some(text), _) if self.params_are_bpx() => ParameterSet::from_bpx_json(text)?,
            (Some(text), _) => ParameterSet::from_toml(text)?,
            (None, Some(p)) => anyhow::bail!("--params {}: not read yet", p.display()),
            (None, None) => ParameterSet::nmc_pouch(),
        };
        if let Some(form) = &self.model_form {
            set.model_form =
                ModelForm::preset(form).map_err(|e| anyhow::anyhow!("model_form: {e}"))?;
        }
        if let Some(life) = &self.lifetime {
            // The very message the packs get, applied as the plant applies it.
            battery_plant::convert::side_reactions(&life.degradation()?, &mut set)
                .map_err(|e| anyhow::anyhow!("lifetime: {e}"))?;
        }
        let grid = Grid::for_form(&set.model_form);
        Model::new(set, grid).map_err(anyhow::Error::msg)
    }

    /// Checks the settings the plant would refuse, so that a run fails before it starts.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.cell_model()?;
        anyhow::ensure!(
            self.episodes >= 1
                && self.cells >= 1
                && self.eval_every >= 1
                && self.checkpoint_every >= 1,
            "episodes, cells, eval_every and checkpoint_every must be >= 1"
        );
        if let Some(v) = self.plating_limit_v {
            anyhow::ensure!(
                (-0.5..=0.5).contains(&v),
                "plating_limit_v must lie in [-0.5, 0.5] V, got {v}"
            );
        }
        let w = self.plating_weight_per_v;
        anyhow::ensure!(
            (-1e6..=0.0).contains(&w),
            "plating_weight_per_v must lie in [-1e6, 0] per V, got {w}"
        );
        if let Some([lo, hi]) = self.ambient_k_range {
            let (min_k, max_k) = battery_model::TEMP_RANGE_K;
            anyhow::ensure!(
                (min_k..=max_k).contains(&lo) && (min_k..=max_k).contains(&hi) && lo <= hi,
                "ambient_k_range must satisfy {min_k} <= LO <= HI <= {max_k} K, got {lo},{hi}"
            );
        }
        anyhow::ensure!(
            self.series == 0 || self.obs != ObsMode::Full,
            "series strings are observed through their BMS view: use obs reduced or outputs"
        );
        for (name, x) in [
            ("diffusivity_spread", self.diffusivity_spread),
            ("heat_spread", self.heat_spread),
        ] {
            anyhow::ensure!(
                (0.0..1.0).contains(&x),
                "{name} must lie in [0, 1), got {x}"
            );
        }
        let f = self.film_resistance_spread_ohm_m2;
        anyhow::ensure!(
            f.is_finite() && f >= 0.0,
            "film_resistance_spread_ohm_m2 must be >= 0, got {f}"
        );
        // The acceleration is checked where `cell_model` applies it, above.
        if let Some(life) = &self.lifetime {
            let w = life.lithium_loss_weight_per_ah;
            anyhow::ensure!(
                w.is_finite() && (-1e9..=0.0).contains(&w),
                "lifetime.lithium_loss_weight_per_ah must lie in [-1e9, 0] per A h, got {w}"
            );
        }
        Ok(())
    }

    /// The study's adaptation run of this fresh-cell run: `episodes` on the aged cell with
    /// the `adaptation` settings, everything else as here.
    pub fn adaptation_run(&self, episodes: usize) -> Self {
        Self {
            cell: CellPreset::Aged,
            episodes,
            updates_per_transition: self.adaptation.updates_per_transition,
            noise: self.adaptation.noise,
            ..self.clone()
        }
    }

    /// Cells per unit the policy drives: the string length, or 1.
    pub fn cells_per_unit(&self) -> u32 {
        self.series.max(1)
    }

    /// Whether observations end with the cell's capacity.
    pub fn observe_capacity(&self) -> bool {
        self.lifetime.as_ref().is_some_and(|l| l.observe_capacity)
    }

    /// Whether observations end with the cell's ambient temperature (before any capacity).
    pub fn observe_ambient(&self) -> bool {
        self.ambient_k_range.is_some()
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            obs: ObsMode::Reduced,
            episodes: 3000,
            cells: 16,
            seed: 0,
            control_step_s: 60.0,
            cell: CellPreset::Fresh,
            learner: LearnerConfig::default(),
            noise: NoiseConfig::default(),
            replay_capacity: 100_000,
            batch_size: 64,
            updates_per_transition: 1,
            eval_every: 10,
            eval_random_cells: 4,
            checkpoint_every: 100,
            validation_ocv_v: 3.6,
            validation_temp_k: 300.15,
            plating_limit_v: None,
            plating_weight_per_v: -100.0,
            bms_current_limit: false,
            ambient_k_range: None,
            series: 0,
            diffusivity_spread: 0.0,
            heat_spread: 0.0,
            film_resistance_spread_ohm_m2: 0.0,
            cell_streams: false,
            init_replay: false,
            adaptation: Adaptation::default(),
            tensorboard: true,
            params: None,
            model_form: None,
            cell_file: None,
            lifetime: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_adaptation_run_learns_twice_per_transition_with_more_noise_and_the_fresh_run_keeps_the_papers(
    ) {
        let fresh = TrainConfig::default();
        let papers_noise = NoiseConfig::Gaussian {
            std: 0.1,
            clip: 0.3,
        };
        assert_eq!(
            (fresh.updates_per_transition, fresh.noise),
            (1, papers_noise),
            "the paper's fresh run"
        );
        let aged = fresh.adaptation_run(1500);
        assert_eq!(
            (
                aged.cell,
                aged.episodes,
                aged.updates_per_transition,
                aged.noise
            ),
            (
                CellPreset::Aged,
                1500,
                2,
                NoiseConfig::Gaussian {
                    std: 0.2,
                    clip: 0.3
                }
            )
        );
        assert_eq!(
            TrainConfig {
                cell: CellPreset::Fresh,
                episodes: fresh.episodes,
                updates_per_transition: 1,
                noise: papers_noise,
                ..aged
            },
            fresh,
            "nothing else differs"
        );
    }
}

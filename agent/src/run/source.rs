//! Where a trained run's networks and configuration are, for the commands that take a
//! checkpoint or a run directory (`eval --checkpoint`, `train --init-from`): the networks sit
//! in the run directory (the latest), in its `policy/` (the selected ones, which may also
//! have been copied out of the run) or in a checkpoint under `resume/`; the configuration
//! that made them is the `config.toml` beside them, else the run directory's. Before a
//! network is built, the configuration a command will use is checked against the one that
//! trained the networks and against the networks' own input layer, so that a mismatch is
//! said in a line that names both sizes and the flag to change.

use crate::config::{ObsMode, TrainConfig, CONFIG_FILE};
use crate::ddpg::files::tensor_shape;
use crate::plant::env::Observer;
use crate::run::selection::policy_dir;
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

/// Trained networks and the configuration of the run that trained them.
#[derive(Debug, Clone)]
pub struct Source {
    /// The directory that holds the networks.
    pub networks: PathBuf,
    /// The actor file.
    pub actor: PathBuf,
    /// The run's configuration and the file it was read from; None when no `config.toml`
    /// was found (see [`Source::looked_in`]).
    pub config: Option<(PathBuf, TrainConfig)>,
    /// Where the configuration was looked for, in order.
    pub looked_in: Vec<PathBuf>,
}

/// Which of the flags that shape the networks' input a command line gave, to name the one
/// that contradicts the networks.
#[derive(Debug, Clone, Default)]
pub struct Given {
    /// `--obs`.
    pub obs: bool,
    /// `--series`.
    pub series: bool,
    /// `--ambient-k-range`.
    pub ambient: bool,
    /// `--observe-capacity`.
    pub capacity: bool,
    /// `--config FILE`.
    pub config: Option<PathBuf>,
}

impl Given {
    /// How to name what set a setting that the command line changed: the flag when given,
    /// else the --config file.
    fn setter(&self, flag_given: bool, flag: &str) -> String {
        match (&self.config, flag_given) {
            (_, true) | (None, false) => flag.to_string(),
            (Some(file), false) => format!("--config {}", file.display()),
        }
    }
}

impl Source {
    /// For `eval --checkpoint PATH`: an actor file, or a directory that holds one (a run
    /// directory stands for its selected policy, `policy/`).
    pub fn checkpoint(path: &Path) -> Result<Self> {
        if path.is_dir() {
            return Self::run(path);
        }
        if !path.exists() {
            bail!(
                "no such file: {} (a run's selected policy is RUN/policy/actor.ot, its latest \
                 networks RUN/actor.ot; a run directory works too)",
                path.display()
            );
        }
        // The file itself first: a file that is no checkpoint says so, whatever lies beside it.
        tensor_shape(path, "l1.weight")?;
        let networks = match path.parent() {
            Some(dir) if !dir.as_os_str().is_empty() => dir.to_path_buf(),
            _ => PathBuf::from("."),
        };
        Ok(Self::at(networks, path.to_path_buf()))
    }

    /// For `train --init-from DIR`: a run directory (its selected policy, or the networks
    /// of a run written before selection existed) or a directory of networks (`policy/`, a
    /// checkpoint under `resume/`).
    pub fn run(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            bail!("no such run directory: {}", dir.display());
        }
        let networks = policy_dir(dir);
        let actor = networks.join("actor.ot");
        if !actor.exists() {
            bail!(
                "{} holds no networks (no actor.ot there or in its policy/): give a run \
                 directory, its policy/, or an actor.ot",
                dir.display()
            );
        }
        tensor_shape(&actor, "l1.weight")?;
        Ok(Self::at(networks, actor))
    }

    fn at(networks: PathBuf, actor: PathBuf) -> Self {
        let looked_in = config_candidates(&networks);
        // A config.toml that does not read is reported when the configuration is used.
        let config = looked_in
            .iter()
            .find(|p| p.is_file())
            .and_then(|p| Some((p.clone(), TrainConfig::from_file(p).ok()?)));
        Self {
            networks,
            actor,
            config,
            looked_in,
        }
    }

    /// The run's configuration, or an error that says where it was looked for and what to
    /// do without it.
    pub fn run_config(&self) -> Result<(PathBuf, TrainConfig)> {
        if let Some(found) = &self.config {
            return Ok(found.clone());
        }
        if let Some(bad) = self.looked_in.iter().find(|p| p.is_file()) {
            TrainConfig::from_file(bad)?;
        }
        let places: Vec<String> = self
            .looked_in
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        bail!(
            "no configuration for the networks in {}: no {}; give the settings of the run \
             that trained them with --config FILE (the config.toml ddpg-agent wrote for it)",
            self.networks.display(),
            places.join(" or ")
        )
    }

    /// Checks that `cfg` (the run's configuration with a command line's flags on top) fits
    /// the networks: the flags in `given` may not change what the networks observe or their
    /// sizes, and the actor file's input layer must take `cfg`'s observations.
    pub fn check_fits(&self, cfg: &TrainConfig, given: &Given) -> Result<()> {
        if let Some((path, run)) = &self.config {
            contradiction(&self.networks, path, run, cfg, given)?;
        }
        let shape = tensor_shape(&self.actor, "l1.weight")?;
        let [hidden, inputs] = shape[..] else {
            bail!(
                "{}: l1.weight is {shape:?}, not a layer",
                self.actor.display()
            );
        };
        let ours = Observer::for_run(cfg).dim() as i64;
        let from = match &self.config {
            Some((path, _)) if given.config.is_none() => path.clone(),
            _ => given.config.clone().unwrap_or_default(),
        };
        if inputs != ours {
            bail!(
                "{} takes {inputs} inputs per observation ({}); the configuration of {} gives \
                 {ours} ({}): use the configuration of the run that trained it (--config \
                 RUN/config.toml)",
                self.actor.display(),
                modes_with(inputs as usize),
                from.display(),
                describe(cfg)
            );
        }
        if hidden != cfg.learner.actor_hidden[0] {
            bail!(
                "{} has a first hidden layer of {hidden}; the configuration of {} has {} \
                 (learner.actor_hidden): use the configuration of the run that trained it",
                self.actor.display(),
                from.display(),
                cfg.learner.actor_hidden[0]
            );
        }
        Ok(())
    }
}

/// Where the configuration of the networks in `networks` may be: beside them, then, for a
/// run's `policy/` or a checkpoint under its `resume/`, in the run directory.
fn config_candidates(networks: &Path) -> Vec<PathBuf> {
    let mut out = vec![networks.join(CONFIG_FILE)];
    let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    let parent = networks.parent();
    match (name(networks).as_deref(), parent) {
        (Some("policy"), Some(run)) => out.push(run.join(CONFIG_FILE)),
        (_, Some(up)) if name(up).as_deref() == Some("resume") => {
            if let Some(run) = up.parent() {
                out.push(run.join(CONFIG_FILE));
            }
        }
        _ => {}
    }
    out
}

/// The first setting in which `cfg` departs from the run `run` (read from `path`) in a way
/// the networks in `networks` cannot follow, as an error naming the flag that did it.
fn contradiction(
    networks: &Path,
    path: &Path,
    run: &TrainConfig,
    cfg: &TrainConfig,
    given: &Given,
) -> Result<()> {
    let (theirs, ours) = (Observer::for_run(run).dim(), Observer::for_run(cfg).dim());
    let trained = format!(
        "{} was trained with {} ({theirs} inputs per observation; {})",
        networks.display(),
        describe(run),
        path.display()
    );
    let fix = "drop it to use the run's own setting";
    if cfg.obs != run.obs {
        let obs = format!("{:?}", cfg.obs).to_lowercase();
        let setter = given.setter(given.obs, &format!("--obs {obs}"));
        bail!(
            "{trained}; {setter} gives {ours} inputs: {fix}, or use a run trained with --obs {obs}"
        );
    }
    if ours != theirs {
        let setter = if cfg.observe_ambient() != run.observe_ambient() {
            given.setter(given.ambient, "--ambient-k-range")
        } else if cfg.observe_capacity() != run.observe_capacity() {
            given.setter(given.capacity, "--observe-capacity")
        } else {
            given.setter(given.series, &format!("--series {}", cfg.series))
        };
        bail!(
            "{trained}; {setter} gives {ours} inputs ({}): {fix}",
            describe(cfg)
        );
    }
    let sizes = |c: &TrainConfig| {
        (
            c.learner.actor_hidden,
            c.learner.critic_hidden,
            c.learner.twin_critics,
        )
    };
    if sizes(cfg) != sizes(run) {
        let setter = given.setter(false, "the configuration");
        bail!(
            "{} has actor layers {:?}, critic layers {:?}, twin critics {} ({}); {setter} has \
             {:?}, {:?}, {}: keep the run's learner sizes",
            networks.display(),
            run.learner.actor_hidden,
            run.learner.critic_hidden,
            run.learner.twin_critics,
            path.display(),
            cfg.learner.actor_hidden,
            cfg.learner.critic_hidden,
            cfg.learner.twin_critics
        );
    }
    Ok(())
}

/// What a configuration makes the networks observe, in words.
fn describe(cfg: &TrainConfig) -> String {
    let mut out = format!("obs = {:?}", cfg.obs).to_lowercase();
    if cfg.observe_ambient() {
        out.push_str(", the ambient observed (--ambient-k-range)");
    }
    if cfg.series > 0 {
        out.push_str(&format!(", strings of {} (--series)", cfg.series));
    }
    if cfg.observe_capacity() {
        out.push_str(", the capacity observed (--observe-capacity)");
    }
    out
}

/// The observations with `inputs` values, in words: which modes give that many.
fn modes_with(inputs: usize) -> String {
    let mut found = Vec::new();
    for obs in [ObsMode::Reduced, ObsMode::Outputs, ObsMode::Full] {
        for ambient in [false, true] {
            for series in [0, 2] {
                let cfg = TrainConfig {
                    obs,
                    series,
                    ambient_k_range: ambient.then_some([298.15, 298.15]),
                    ..TrainConfig::default()
                };
                if cfg.validate().is_ok() && Observer::for_run(&cfg).dim() == inputs {
                    found.push(describe(&cfg).replace(", strings of 2", ", strings"));
                }
            }
        }
    }
    match found.len() {
        0 => "no observation mode of this ddpg-agent".to_string(),
        _ => found.join("; or "),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_policy_or_checkpoint_directory_finds_the_runs_configuration_above_it() {
        let run = Path::new("/runs/r");
        assert_eq!(
            config_candidates(&run.join("policy")),
            [run.join("policy/config.toml"), run.join("config.toml")]
        );
        assert_eq!(
            config_candidates(&run.join("resume/ep-0000100-1")),
            [
                run.join("resume/ep-0000100-1/config.toml"),
                run.join("config.toml")
            ]
        );
        // A run directory's own: never the study's config.toml above it.
        assert_eq!(config_candidates(run), [run.join("config.toml")]);
    }

    #[test]
    fn an_input_count_names_the_modes_that_give_it() {
        assert_eq!(
            modes_with(2),
            "obs = reduced; or obs = reduced, strings (--series)"
        );
        let three = modes_with(3);
        assert!(
            three.contains("obs = outputs") && three.contains("reduced, the ambient observed"),
            "{three}"
        );
        assert!(
            modes_with(61).starts_with("obs = full"),
            "{}",
            modes_with(61)
        );
        assert_eq!(modes_with(7), "no observation mode of this ddpg-agent");
    }

    #[test]
    fn flags_that_change_the_inputs_are_refused_by_name() {
        let run = TrainConfig {
            obs: ObsMode::Full,
            ..TrainConfig::default()
        };
        let cfg = TrainConfig::default();
        let given = Given {
            obs: true,
            ..Given::default()
        };
        let err = contradiction(
            Path::new("R/policy"),
            Path::new("R/config.toml"),
            &run,
            &cfg,
            &given,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("obs = full (61 inputs")
                && err.contains("--obs reduced gives 2 inputs")
                && err.contains("drop it"),
            "{err}"
        );
        let ambient = TrainConfig {
            ambient_k_range: Some([283.15, 313.15]),
            plating_limit_v: Some(0.0),
            ..TrainConfig::default()
        };
        let without = TrainConfig {
            plating_limit_v: Some(0.0),
            ..TrainConfig::default()
        };
        let err = contradiction(
            Path::new("R"),
            Path::new("R/config.toml"),
            &ambient,
            &without,
            &Given {
                config: Some("other.toml".into()),
                ..Given::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("(3 inputs") && err.contains("--config other.toml gives 2 inputs"),
            "{err}"
        );
        // Settings that leave the inputs alone are overrides, not contradictions.
        let aged = TrainConfig {
            cell: crate::config::CellPreset::Aged,
            plating_limit_v: Some(0.0),
            ..run.clone()
        };
        contradiction(
            Path::new("R"),
            Path::new("R/config.toml"),
            &run,
            &aged,
            &given,
        )
        .unwrap();
    }
}

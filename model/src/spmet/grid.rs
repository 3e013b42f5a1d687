//! The model's spatial resolution.

/// Spatial resolution of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    /// Radial intervals in an anode particle.
    pub particle_n: usize,
    /// Radial intervals in a cathode particle.
    pub particle_p: usize,
    /// Electrolyte intervals in anode, separator and cathode.
    pub electrolyte: [usize; 3],
}

impl Default for Grid {
    /// The paper's 61-state grid: 20 radial intervals, 10 | 5 | 10 across the cell.
    fn default() -> Self {
        Self {
            particle_n: 20,
            particle_p: 20,
            electrolyte: [10, 5, 10],
        }
    }
}

impl Grid {
    /// The grid a model form is meant for: the paper's 61 states for the paper's SPMeT; for
    /// any PyBaMM term, 80 radial intervals and 80 | 40 | 80 across the cell. That is the
    /// coarsest grid measured to meet the PyBaMM cross-check's targets with margin on every
    /// cell and protocol (docs/fidelity.md): on Chen2020 at 2C charge, the hard case, it is
    /// 0.66 mV RMS and -0.26 % end of charge from PyBaMM's converged SPMe, where 40 and
    /// 40 | 20 | 40 were 1.97 mV and -1.12 % against targets of 2 mV and 0.5 %.
    pub fn for_form(form: &crate::forms::ModelForm) -> Self {
        if *form == crate::forms::ModelForm::PAPER {
            Self::default()
        } else {
            Self {
                particle_n: 80,
                particle_p: 80,
                electrolyte: [80, 40, 80],
            }
        }
    }

    /// Checks the grid can be built, naming the field that cannot.
    pub fn validate(&self) -> Result<(), String> {
        for (name, n) in [
            ("particle_n", self.particle_n),
            ("particle_p", self.particle_p),
        ] {
            if !(4..=200).contains(&n) {
                return Err(format!("grid.{name} must lie in [4, 200], got {n}"));
            }
        }
        if self.electrolyte.iter().any(|n| !(4..=200).contains(n)) {
            return Err(format!(
                "grid.electrolyte intervals must each lie in [4, 200], got {:?}",
                self.electrolyte
            ));
        }
        Ok(())
    }
}

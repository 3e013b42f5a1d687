//! What a cell reports after each step, and why a cell can stop.

use super::lanes::Real;

/// Measurements and internal quantities of one cell at one instant (of several cells, one
/// per lane, when `R` is a vector type).
///
/// `current_a` is positive when charging, as everywhere outside `model::spmet`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Outputs<R = f64> {
    /// Applied current, A (positive = charging).
    pub current_a: R,
    /// Terminal voltage, V.
    pub voltage_v: R,
    /// Lumped cell temperature, K.
    pub temp_k: R,
    /// Anode state of charge from the bulk stoichiometry, -.
    pub soc: R,
    /// Bulk anode stoichiometry, -.
    pub theta_bulk_n: R,
    /// Bulk cathode stoichiometry, -.
    pub theta_bulk_p: R,
    /// Anode surface stoichiometry, -.
    pub theta_surf_n: R,
    /// Cathode surface stoichiometry, -.
    pub theta_surf_p: R,
    /// Open-circuit voltage at the bulk stoichiometries, V.
    pub ocv_v: R,
    /// Anode reaction overpotential, V.
    pub eta_n_v: R,
    /// Cathode reaction overpotential, V.
    pub eta_p_v: R,
    /// Heat generated, W.
    pub heat_w: R,
    /// Electrolyte concentration at the anode current collector, mol/m^3.
    pub ce_anode_collector_mol_m3: R,
    /// Electrolyte concentration at the anode|separator interface, mol/m^3.
    pub ce_anode_separator_mol_m3: R,
    /// Electrolyte concentration at the separator|cathode interface, mol/m^3.
    pub ce_separator_cathode_mol_m3: R,
    /// Electrolyte concentration at the cathode current collector, mol/m^3.
    pub ce_cathode_collector_mol_m3: R,
    /// Lithium-plating overpotential at the anode|separator side (phi_s - phi_e vs Li/Li+), V.
    /// Plating is thermodynamically possible where it is below zero.
    pub plating_overpotential_v: R,
    /// phi_s - phi_e at the anode's particle surface, the film's drop included, against the
    /// anode's mean electrolyte potential (PyBaMM's x-averaged "surface potential
    /// difference"), V: what drives the side reactions.
    pub anode_surface_potential_v: R,
}

impl<R: Real> Outputs<R> {
    /// The outputs of the cell in lane `i`.
    pub fn lane(&self, i: usize) -> Outputs {
        Outputs {
            current_a: self.current_a.lane(i),
            voltage_v: self.voltage_v.lane(i),
            temp_k: self.temp_k.lane(i),
            soc: self.soc.lane(i),
            theta_bulk_n: self.theta_bulk_n.lane(i),
            theta_bulk_p: self.theta_bulk_p.lane(i),
            theta_surf_n: self.theta_surf_n.lane(i),
            theta_surf_p: self.theta_surf_p.lane(i),
            ocv_v: self.ocv_v.lane(i),
            eta_n_v: self.eta_n_v.lane(i),
            eta_p_v: self.eta_p_v.lane(i),
            heat_w: self.heat_w.lane(i),
            ce_anode_collector_mol_m3: self.ce_anode_collector_mol_m3.lane(i),
            ce_anode_separator_mol_m3: self.ce_anode_separator_mol_m3.lane(i),
            ce_separator_cathode_mol_m3: self.ce_separator_cathode_mol_m3.lane(i),
            ce_cathode_collector_mol_m3: self.ce_cathode_collector_mol_m3.lane(i),
            plating_overpotential_v: self.plating_overpotential_v.lane(i),
            anode_surface_potential_v: self.anode_surface_potential_v.lane(i),
        }
    }
}

/// Why a cell stopped: its state left the physical domain or the solver failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Fault {
    /// A stoichiometry left (0, 1): the electrode is full or empty.
    #[error("{electrode} {which} stoichiometry {value:.4} left (0, 1)")]
    Stoichiometry {
        /// `anode` or `cathode`.
        electrode: &'static str,
        /// `surface` or `bulk`.
        which: &'static str,
        /// The offending value.
        value: f64,
    },
    /// The electrolyte ran out of salt somewhere.
    #[error("electrolyte concentration {value_mol_m3:.1} mol/m^3 is not positive")]
    ElectrolyteDepleted {
        /// The lowest concentration found.
        value_mol_m3: f64,
    },
    /// The temperature left the range the correlations are valid in.
    #[error("temperature {temp_k:.1} K is outside [{min_k}, {max_k}] K")]
    Temperature {
        /// The temperature reached.
        temp_k: f64,
        /// Lowest accepted.
        min_k: f64,
        /// Highest accepted.
        max_k: f64,
    },
    /// A quantity became NaN or infinite.
    #[error("{quantity} is not finite")]
    NotFinite {
        /// Which output.
        quantity: &'static str,
    },
}

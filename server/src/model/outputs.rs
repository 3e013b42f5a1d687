//! What a cell reports after each step, and why a cell can stop.

/// Measurements and internal quantities of one cell at one instant.
///
/// `current_a` is positive when charging, as everywhere outside `model::spmet`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Outputs {
    /// Applied current, A (positive = charging).
    pub current_a: f64,
    /// Terminal voltage, V.
    pub voltage_v: f64,
    /// Lumped cell temperature, K.
    pub temp_k: f64,
    /// Anode state of charge from the bulk stoichiometry, -.
    pub soc: f64,
    /// Bulk anode stoichiometry, -.
    pub theta_bulk_n: f64,
    /// Bulk cathode stoichiometry, -.
    pub theta_bulk_p: f64,
    /// Anode surface stoichiometry, -.
    pub theta_surf_n: f64,
    /// Cathode surface stoichiometry, -.
    pub theta_surf_p: f64,
    /// Open-circuit voltage at the bulk stoichiometries, V.
    pub ocv_v: f64,
    /// Anode reaction overpotential, V.
    pub eta_n_v: f64,
    /// Cathode reaction overpotential, V.
    pub eta_p_v: f64,
    /// Heat generated, W.
    pub heat_w: f64,
    /// Electrolyte concentration at the anode current collector, mol/m^3.
    pub ce_anode_collector_mol_m3: f64,
    /// Electrolyte concentration at the anode|separator interface, mol/m^3.
    pub ce_anode_separator_mol_m3: f64,
    /// Electrolyte concentration at the separator|cathode interface, mol/m^3.
    pub ce_separator_cathode_mol_m3: f64,
    /// Electrolyte concentration at the cathode current collector, mol/m^3.
    pub ce_cathode_collector_mol_m3: f64,
    /// Lithium-plating overpotential at the anode|separator side (phi_s - phi_e vs Li/Li+), V.
    /// Plating is thermodynamically possible where it is below zero.
    pub plating_overpotential_v: f64,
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

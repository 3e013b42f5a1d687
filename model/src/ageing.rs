//! Per-cell deviations from the parameter set: ageing and cell-to-cell variation.

/// Ageing and manufacturing spread of one cell, applied on top of its parameter set.
///
/// The default is a fresh, nominal cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ageing {
    /// Extra SEI film resistance of the anode, Ohm m^2 (added to the set's value).
    pub film_resistance_n_ohm_m2: f64,
    /// Extra film resistance of the cathode, Ohm m^2.
    pub film_resistance_p_ohm_m2: f64,
    /// Multiplier on the generated heat (1 = nominal).
    pub heat_generation_factor: f64,
    /// Fraction of the cyclable lithium inventory lost, in [0, 1).
    pub lithium_inventory_loss: f64,
    /// Fraction of anode active material lost, in [0, 1).
    pub active_material_loss_n: f64,
    /// Fraction of cathode active material lost, in [0, 1).
    pub active_material_loss_p: f64,
    /// Multiplier on both solid diffusivities (1 = nominal).
    pub diffusivity_scale: f64,
}

impl Default for Ageing {
    fn default() -> Self {
        Self {
            film_resistance_n_ohm_m2: 0.0,
            film_resistance_p_ohm_m2: 0.0,
            heat_generation_factor: 1.0,
            lithium_inventory_loss: 0.0,
            active_material_loss_n: 0.0,
            active_material_loss_p: 0.0,
            diffusivity_scale: 1.0,
        }
    }
}

impl Ageing {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            (
                "film_resistance_n_ohm_m2",
                self.film_resistance_n_ohm_m2,
                0.0,
                1.0,
            ),
            (
                "film_resistance_p_ohm_m2",
                self.film_resistance_p_ohm_m2,
                0.0,
                1.0,
            ),
            (
                "heat_generation_factor",
                self.heat_generation_factor,
                0.0,
                100.0,
            ),
            (
                "lithium_inventory_loss",
                self.lithium_inventory_loss,
                0.0,
                0.99,
            ),
            (
                "active_material_loss_n",
                self.active_material_loss_n,
                0.0,
                0.99,
            ),
            (
                "active_material_loss_p",
                self.active_material_loss_p,
                0.0,
                0.99,
            ),
            ("diffusivity_scale", self.diffusivity_scale, 1e-3, 1e3),
        ];
        for (name, v, lo, hi) in fields {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(format!("ageing.{name} must lie in [{lo}, {hi}], got {v}"));
            }
        }
        Ok(())
    }
}

/// Everything that makes one cell of a batch itself: its ageing and surroundings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellConfig {
    /// Ageing and variation.
    pub ageing: Ageing,
    /// Ambient (coolant) temperature, K.
    pub ambient_temp_k: f64,
}

impl CellConfig {
    /// A fresh cell at the given ambient temperature.
    pub fn fresh(ambient_temp_k: f64) -> Self {
        Self {
            ageing: Ageing::default(),
            ambient_temp_k,
        }
    }
}

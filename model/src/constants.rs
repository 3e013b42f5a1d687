//! Physical constants, with the values the paper's reference code uses.

/// Faraday's constant, C/mol.
pub const FARADAY_C_MOL: f64 = 96485.3329;
/// Gas constant, J/(mol K).
pub const GAS_CONSTANT_J_MOL_K: f64 = 8.314472;

//! A cell's state: initial conditions, OCV and its inversion, lithium inventory and the
//! state as physical quantities.

use super::faults::TEMP_RANGE_K;
use super::Model;
use crate::ageing::{Ageing, CellConfig};

impl Model {
    /// Anode stoichiometry at a state of charge.
    pub fn theta_n_at_soc(&self, soc: f64) -> f64 {
        let a = &self.params.anode;
        a.stoich_soc0 + soc * (a.stoich_soc1 - a.stoich_soc0)
    }

    /// Uniform cathode stoichiometry that conserves lithium given the anode's.
    fn theta_p_for(&self, theta_n: f64, ageing: &Ageing) -> f64 {
        self.theta_p_with(theta_n, ageing, self.solid_inventory_mol(ageing, 0.0))
    }

    /// The lithium a relaxed cell holds in its particles, mol: the set's inventory, less
    /// the ageing preset's share and `lost_mol` taken by side reactions.
    fn solid_inventory_mol(&self, ageing: &Ageing, lost_mol: f64) -> f64 {
        self.params.cell.lithium_inventory_mol * (1.0 - ageing.lithium_inventory_loss) - lost_mol
    }

    /// The solid volume fractions of the electrodes (anode, cathode), less the active
    /// material `ageing` has lost.
    fn solid_fractions(&self, ageing: &Ageing) -> (f64, f64) {
        let p = &self.params;
        (
            p.anode.solid_fraction * (1.0 - ageing.active_material_loss_n),
            p.cathode.solid_fraction * (1.0 - ageing.active_material_loss_p),
        )
    }

    /// Moles of lithium per unit stoichiometry of each electrode's solid (anode, cathode).
    pub(super) fn solid_capacities_mol(&self, ageing: &Ageing) -> (f64, f64) {
        let p = &self.params;
        let area = p.cell.area_m2;
        let (eps_n, eps_p) = self.solid_fractions(ageing);
        (
            eps_n * p.anode.thickness_m * area * p.anode.max_concentration_mol_m3,
            eps_p * p.cathode.thickness_m * area * p.cathode.max_concentration_mol_m3,
        )
    }

    /// Uniform cathode stoichiometry when the particles hold `n_li_mol` and the anode is at
    /// `theta_n`.
    fn theta_p_with(&self, theta_n: f64, ageing: &Ageing, n_li_mol: f64) -> f64 {
        // The anode's share multiplied in this order (not as its capacity times theta_n), so
        // that fresh cells start where they always have, to the bit (the agent's fingerprint
        // test holds every start to it).
        let p = &self.params;
        let (eps_n, _) = self.solid_fractions(ageing);
        let li_n = eps_n
            * p.anode.thickness_m
            * p.cell.area_m2
            * theta_n
            * p.anode.max_concentration_mol_m3;
        (n_li_mol - li_n) / self.solid_capacities_mol(ageing).1
    }

    /// Open-circuit voltage of a relaxed cell at a state of charge, V.
    pub fn ocv_at_soc(&self, soc: f64, ageing: &Ageing) -> f64 {
        let th_n = self.theta_n_at_soc(soc);
        let th_p = self.theta_p_for(th_n, ageing);
        self.params.cathode.ocp.potential_v(th_p) - self.params.anode.ocp.potential_v(th_n)
    }

    /// State of charge whose relaxed OCV is `ocv_v`, by bisection over [0, 1].
    pub fn soc_at_ocv(&self, ocv_v: f64, ageing: &Ageing) -> Result<f64, String> {
        let (lo_v, hi_v) = (self.ocv_at_soc(0.0, ageing), self.ocv_at_soc(1.0, ageing));
        if !(ocv_v >= lo_v && ocv_v <= hi_v) {
            return Err(format!(
                "open-circuit voltage {ocv_v} V is outside [{lo_v:.4}, {hi_v:.4}] V"
            ));
        }
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.ocv_at_soc(mid, ageing) < ocv_v {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }

    /// A relaxed cell at `soc` and `temp_k`: uniform particles, uniform electrolyte.
    pub fn initial_state(
        &self,
        soc: f64,
        temp_k: f64,
        cfg: &CellConfig,
    ) -> Result<Vec<f64>, String> {
        self.relaxed_state(soc, temp_k, cfg, 0.0)
    }

    /// A relaxed cell at `soc` and `temp_k` that keeps the age of `aged` (a state of the same
    /// cell): its degradation states, and the lithium they hold missing from the cathode, so
    /// that lithium stays conserved across the reset. Without side reactions, a fresh cell.
    pub fn aged_initial_state(
        &self,
        soc: f64,
        temp_k: f64,
        cfg: &CellConfig,
        aged: &[f64],
    ) -> Result<Vec<f64>, String> {
        let Some(d) = self.degradation_state(aged, cfg) else {
            return self.initial_state(soc, temp_k, cfg);
        };
        let mut state = self.relaxed_state(soc, temp_k, cfg, d.lithium_lost_mol())?;
        let first = self.temp_index() + 1;
        state[first..].copy_from_slice(&aged[first..]);
        Ok(state)
    }

    /// A relaxed state with `lost_mol` of the inventory gone to side reactions (the
    /// degradation states left at zero).
    fn relaxed_state(
        &self,
        soc: f64,
        temp_k: f64,
        cfg: &CellConfig,
        lost_mol: f64,
    ) -> Result<Vec<f64>, String> {
        if !(soc.is_finite() && (0.0..=1.0).contains(&soc)) {
            return Err(format!("initial SOC must lie in [0, 1], got {soc}"));
        }
        if !(temp_k.is_finite() && temp_k >= TEMP_RANGE_K.0 && temp_k <= TEMP_RANGE_K.1) {
            return Err(format!(
                "initial temperature must lie in [{}, {}] K, got {temp_k}",
                TEMP_RANGE_K.0, TEMP_RANGE_K.1
            ));
        }
        cfg.ageing.validate()?;
        let th_n = self.theta_n_at_soc(soc);
        let th_p = self.theta_p_with(
            th_n,
            &cfg.ageing,
            self.solid_inventory_mol(&cfg.ageing, lost_mol),
        );
        if !(th_p > 0.0 && th_p < 1.0) {
            return Err(format!(
                "lithium inventory puts the cathode stoichiometry at {th_p:.4}, outside (0, 1)"
            ));
        }
        let mut state = vec![0.0; self.state_len()];
        let (zn, zp, ce, t) = self.split_mut(&mut state);
        self.anode
            .uniform(th_n * self.params.anode.max_concentration_mol_m3, zn);
        self.cathode
            .uniform(th_p * self.params.cathode.max_concentration_mol_m3, zp);
        ce.fill(self.params.electrolyte.initial_concentration_mol_m3);
        *t = temp_k;
        Ok(state)
    }

    /// Total lithium in both solids, mol (conserved by the scheme to round-off).
    pub fn solid_lithium_mol(&self, state: &[f64], ageing: &Ageing) -> f64 {
        let p = &self.params;
        let (zn, zp, _, _) = self.split(state);
        let (eps_n, eps_p) = self.solid_fractions(ageing);
        p.cell.area_m2
            * (eps_n * p.anode.thickness_m * self.anode.bulk(zn)
                + eps_p * p.cathode.thickness_m * self.cathode.bulk(zp))
    }

    /// Bulk stoichiometries of both particles (anode, cathode) of a state.
    #[inline(always)]
    pub(super) fn bulk_stoichiometries<R: crate::lanes::Real>(&self, state: &[R]) -> [R; 2] {
        let (zn, zp, _, _) = self.split(state);
        [
            self.anode.bulk(zn) / self.params.anode.max_concentration_mol_m3,
            self.cathode.bulk(zp) / self.params.cathode.max_concentration_mol_m3,
        ]
    }

    /// The state as physical quantities: solid nodal concentrations (anode, cathode),
    /// electrolyte interior nodes, temperature; the same length as the state.
    pub fn physical_state(&self, state: &[f64], out: &mut [f64]) {
        let (zn, zp, ce, t) = self.split(state);
        let (nn, np) = (self.anode.len(), self.cathode.len());
        self.anode.nodes(zn, &mut out[..nn]);
        self.cathode.nodes(zp, &mut out[nn..nn + np]);
        out[nn + np..nn + np + ce.len()].copy_from_slice(ce);
        out[nn + np + ce.len()..].copy_from_slice(&state[self.temp_index()..]);
        debug_assert_eq!(out[nn + np + ce.len()], t);
    }
}

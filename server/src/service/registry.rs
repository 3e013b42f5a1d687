//! The server's packs: who exists, how many cells are in use, who has gone idle.

use super::status;
use crate::model::Model;
use crate::plant::Pack;
use battery_proto::v1 as pb;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::broadcast;
use tonic::Status;

/// Resource limits of one server.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Most cells in one pack.
    pub max_cells_per_pack: usize,
    /// Most packs at once.
    pub max_packs: usize,
    /// Most cells over all packs.
    pub max_total_cells: usize,
    /// Largest gRPC message, bytes, either way.
    pub max_message_bytes: usize,
    /// Longest control step, s.
    pub max_control_step_s: f64,
    /// A pack unused for this long is deleted.
    pub idle_timeout: Duration,
    /// Most work in one step of one pack, cell sub-steps (cells x sub-steps per control
    /// step): about 7 s of both cores here at the default.
    pub max_cell_substeps_per_step: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_cells_per_pack: 65_536,
            max_packs: 1_024,
            max_total_cells: 262_144,
            max_message_bytes: 64 << 20,
            max_control_step_s: 3_600.0,
            idle_timeout: Duration::from_secs(300),
            max_cell_substeps_per_step: 10_000_000,
        }
    }
}

/// Telemetry fan-out buffer per pack: a watcher more than this many steps behind skips.
const TELEMETRY_BUFFER: usize = 64;

/// One pack and what the server keeps beside it.
#[derive(Debug)]
pub struct Slot {
    /// The pack; one step at a time.
    pub pack: Arc<tokio::sync::Mutex<Pack>>,
    /// Its cell count (readable without the lock).
    pub num_cells: usize,
    /// Last time a request touched it.
    last_used: Mutex<Instant>,
    /// Telemetry after each step.
    pub telemetry: broadcast::Sender<Arc<pb::PackTelemetry>>,
}

impl Slot {
    /// Marks the pack as in use now.
    pub fn touch(&self) {
        *self.last_used.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
    }

    fn idle_for(&self) -> Duration {
        self.last_used
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .elapsed()
    }
}

#[derive(Debug, Default)]
struct Table {
    packs: HashMap<String, Arc<Slot>>,
    total_cells: usize,
    created: u64,
}

/// All packs of the server.
#[derive(Debug)]
pub struct Registry {
    table: Mutex<Table>,
    /// The limits in force.
    pub limits: Limits,
    /// The built-in model, shared by every pack that uses it.
    pub nmc_pouch: Arc<Model>,
}

impl Registry {
    /// An empty registry.
    pub fn new(limits: Limits) -> Self {
        Self {
            table: Mutex::new(Table::default()),
            limits,
            nmc_pouch: Arc::new(Model::nmc_pouch()),
        }
    }

    fn table(&self) -> std::sync::MutexGuard<'_, Table> {
        self.table.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Refuses a pack of `num_cells` that would break a limit.
    pub fn admit(&self, num_cells: usize) -> Result<(), Status> {
        let l = &self.limits;
        if num_cells > l.max_cells_per_pack {
            return Err(status::resource_exhausted(format!(
                "num_cells {num_cells} exceeds the limit of {} cells per pack",
                l.max_cells_per_pack
            )));
        }
        let t = self.table();
        if t.packs.len() >= l.max_packs {
            return Err(status::resource_exhausted(format!(
                "the server already holds its limit of {} packs",
                l.max_packs
            )));
        }
        if t.total_cells + num_cells > l.max_total_cells {
            return Err(status::resource_exhausted(format!(
                "{num_cells} more cells would exceed the server's limit of {} cells ({} in use)",
                l.max_total_cells, t.total_cells
            )));
        }
        Ok(())
    }

    /// Refuses, before any work, a pack whose every step would exceed the work cap.
    pub fn admit_step_work(&self, num_cells: usize, control_step_s: f64) -> Result<(), Status> {
        let substeps = substeps_per_step(control_step_s);
        let work = num_cells.saturating_mul(substeps);
        let cap = self.limits.max_cell_substeps_per_step;
        if work > cap {
            return Err(status::resource_exhausted(format!(
                "each step of {num_cells} cells at control_step_s {control_step_s} is {work} cell \
                 sub-steps ({substeps} per cell), over the server's max_cell_substeps_per_step \
                 of {cap}: use fewer cells or a shorter control step"
            )));
        }
        Ok(())
    }

    /// Stores a new pack under a fresh id; re-checks the limits under the lock.
    pub fn insert(&self, pack: Pack) -> Result<(String, Arc<Slot>), Status> {
        let num_cells = pack.len();
        self.admit(num_cells)?;
        let mut t = self.table();
        t.created += 1;
        let id = format!("pack-{:06}-{:08x}", t.created, rand::random::<u32>());
        let (telemetry, _) = broadcast::channel(TELEMETRY_BUFFER);
        let slot = Arc::new(Slot {
            pack: Arc::new(tokio::sync::Mutex::new(pack)),
            num_cells,
            last_used: Mutex::new(Instant::now()),
            telemetry,
        });
        t.total_cells += num_cells;
        t.packs.insert(id.clone(), slot.clone());
        Ok((id, slot))
    }

    /// The pack `id`, marked as used.
    pub fn get(&self, id: &str) -> Result<Arc<Slot>, Status> {
        let slot = self
            .table()
            .packs
            .get(id)
            .cloned()
            .ok_or_else(|| not_found(id))?;
        slot.touch();
        Ok(slot)
    }

    /// Deletes pack `id`; false if there was none.
    pub fn remove(&self, id: &str) -> bool {
        let mut t = self.table();
        match t.packs.remove(id) {
            Some(slot) => {
                t.total_cells -= slot.num_cells;
                true
            }
            None => false,
        }
    }

    /// Deletes every pack idle for longer than the timeout; returns their ids.
    pub fn reap_idle(&self) -> Vec<String> {
        let timeout = self.limits.idle_timeout;
        let mut t = self.table();
        let idle: Vec<String> = t
            .packs
            .iter()
            .filter(|(_, s)| s.idle_for() > timeout)
            .map(|(k, _)| k.clone())
            .collect();
        for id in &idle {
            if let Some(slot) = t.packs.remove(id) {
                t.total_cells -= slot.num_cells;
            }
        }
        idle
    }

    /// Number of packs held.
    pub fn len(&self) -> usize {
        self.table().packs.len()
    }

    /// Cells over all packs held.
    pub fn total_cells(&self) -> usize {
        self.table().total_cells
    }

    /// True when no pack is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Sub-steps of one cell in a control step of `control_step_s`.
pub fn substeps_per_step(control_step_s: f64) -> usize {
    (control_step_s / crate::model::spmet::DEFAULT_MAX_SUBSTEP_S)
        .ceil()
        .max(1.0) as usize
}

/// The NOT_FOUND status for an unknown pack id.
pub fn not_found(id: &str) -> Status {
    status::not_found(format!(
        "no pack `{}` (never created, deleted, or reaped after idling)",
        crate::quote::quote(id)
    ))
}

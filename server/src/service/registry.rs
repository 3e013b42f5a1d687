//! The server's packs: who exists, whose they are, how many cells are in use, who has gone
//! idle.

use super::auth::{Caller, Quota};
use super::status;
use battery_model::Model;
use battery_plant::Pack;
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
    /// A pack unused for this long is deleted.
    pub idle_timeout: Duration,
    /// Most work in one step of one pack, cell sub-steps (cells x sub-steps per control
    /// step): about 7 s of both cores here at the default.
    pub max_cell_substeps_per_step: usize,
}

impl Limits {
    /// A quota as large as the server's own limits.
    pub fn server_quota(&self) -> Quota {
        Quota {
            max_cells: self.max_total_cells,
            max_packs: self.max_packs,
        }
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_cells_per_pack: 65_536,
            max_packs: 1_024,
            max_total_cells: 262_144,
            max_message_bytes: 64 << 20,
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

/// The packs of one owner.
#[derive(Debug, Default)]
struct Holdings {
    packs: HashMap<String, Arc<Slot>>,
    cells: usize,
}

#[derive(Debug, Default)]
struct Table {
    /// Packs by owner name, then id: another owner's pack is simply not there.
    owners: HashMap<Arc<str>, Holdings>,
    total_packs: usize,
    total_cells: usize,
    created: u64,
}

impl Table {
    fn remove(&mut self, owner: &str, id: &str) -> bool {
        let Some(holdings) = self.owners.get_mut(owner) else {
            return false;
        };
        let Some(slot) = holdings.packs.remove(id) else {
            return false;
        };
        holdings.cells -= slot.num_cells;
        if holdings.packs.is_empty() {
            self.owners.remove(owner);
        }
        self.total_packs -= 1;
        self.total_cells -= slot.num_cells;
        true
    }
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
        self.admit_locked(&self.table(), num_cells)
    }

    fn admit_locked(&self, t: &Table, num_cells: usize) -> Result<(), Status> {
        let l = &self.limits;
        if num_cells > l.max_cells_per_pack {
            return Err(status::resource_exhausted(format!(
                "num_cells {num_cells} exceeds the limit of {} cells per pack",
                l.max_cells_per_pack
            )));
        }
        if t.total_packs >= l.max_packs {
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

    /// Refuses a pack of `num_cells` that would break `caller`'s quota.
    pub fn admit_quota(&self, caller: &Caller, num_cells: usize) -> Result<(), Status> {
        quota_locked(&self.table(), caller, num_cells)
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

    /// Stores a new pack of `owner` under a fresh id; re-checks the limits and quota.
    pub fn insert(&self, owner: &Caller, pack: Pack) -> Result<(String, Arc<Slot>), Status> {
        let num_cells = pack.len();
        // One lock for the checks and the insertion: concurrent creations cannot both pass.
        let mut t = self.table();
        self.admit_locked(&t, num_cells)?;
        quota_locked(&t, owner, num_cells)?;
        t.created += 1;
        let id = format!("pack-{:06}-{:08x}", t.created, rand::random::<u32>());
        let (telemetry, _) = broadcast::channel(TELEMETRY_BUFFER);
        let slot = Arc::new(Slot {
            pack: Arc::new(tokio::sync::Mutex::new(pack)),
            num_cells,
            last_used: Mutex::new(Instant::now()),
            telemetry,
        });
        t.total_packs += 1;
        t.total_cells += num_cells;
        let holdings = t.owners.entry(owner.name.clone()).or_default();
        holdings.cells += num_cells;
        holdings.packs.insert(id.clone(), slot.clone());
        Ok((id, slot))
    }

    /// The pack `id` of `owner`, marked as used; NOT_FOUND, as for no pack, if it is
    /// another owner's.
    pub fn get(&self, owner: &str, id: &str) -> Result<Arc<Slot>, Status> {
        let slot = self
            .table()
            .owners
            .get(owner)
            .and_then(|h| h.packs.get(id))
            .cloned()
            .ok_or_else(|| not_found(id))?;
        slot.touch();
        Ok(slot)
    }

    /// Deletes pack `id` of `owner`; false if `owner` has none such.
    pub fn remove(&self, owner: &str, id: &str) -> bool {
        self.table().remove(owner, id)
    }

    /// Deletes every pack idle for longer than the timeout; returns their ids.
    pub fn reap_idle(&self) -> Vec<String> {
        let timeout = self.limits.idle_timeout;
        let mut t = self.table();
        let idle: Vec<(Arc<str>, String)> = t
            .owners
            .iter()
            .flat_map(|(owner, h)| {
                h.packs
                    .iter()
                    .filter(|(_, s)| s.idle_for() > timeout)
                    .map(|(id, _)| (owner.clone(), id.clone()))
            })
            .collect();
        for (owner, id) in &idle {
            t.remove(owner, id);
        }
        idle.into_iter().map(|(_, id)| id).collect()
    }

    /// Number of packs held.
    pub fn len(&self) -> usize {
        self.table().total_packs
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

fn quota_locked(t: &Table, caller: &Caller, num_cells: usize) -> Result<(), Status> {
    let (packs, cells) = t
        .owners
        .get(&caller.name)
        .map_or((0, 0), |h| (h.packs.len(), h.cells));
    let (name, q) = (&caller.name, caller.quota);
    if packs >= q.max_packs {
        return Err(status::resource_exhausted(format!(
            "`{name}` already holds its quota of {} packs",
            q.max_packs
        )));
    }
    if cells + num_cells > q.max_cells {
        return Err(status::resource_exhausted(format!(
            "{num_cells} more cells would exceed `{name}`'s quota of {} cells ({cells} in use)",
            q.max_cells
        )));
    }
    Ok(())
}

/// Sub-steps of one cell in a control step of `control_step_s`.
pub fn substeps_per_step(control_step_s: f64) -> usize {
    (control_step_s / battery_model::spmet::DEFAULT_MAX_SUBSTEP_S)
        .ceil()
        .max(1.0) as usize
}

/// The NOT_FOUND status for an unknown pack id.
pub fn not_found(id: &str) -> Status {
    status::not_found(format!(
        "no pack `{}` (never created, deleted, or reaped after idling)",
        battery_model::quote::quote(id)
    ))
}

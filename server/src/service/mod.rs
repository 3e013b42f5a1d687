//! The `battery.v1.PlantService` gRPC service: a thin layer over the plant.

// tonic's `Status` is the error of every handler and of the checks that feed them.
#![allow(clippy::result_large_err)]

pub mod auth;
pub mod metrics;
pub mod registry;
pub mod serve;
pub mod spin;
pub mod status;

use battery_model::{Cancel, CancelOnDrop};
use battery_plant::{convert, AgeOnReset, Pack};
use battery_proto::v1 as pb;
use metrics::Metrics;
use pb::plant_service_server::PlantService;
use registry::{Registry, Slot};
use std::collections::HashSet;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::{mpsc, watch, OwnedMutexGuard};
use tokio_stream::{wrappers::ReceiverStream, Stream};
use tonic::{Request, Response, Status, Streaming};

/// Packs whose step is at most this many cell sub-steps are stepped on the async worker:
/// about 100 us of work, less than handing it to rayon and back costs in latency.
const INLINE_CELL_SUBSTEPS: usize = 32;

/// Telemetry messages queued per watcher connection.
const TELEMETRY_QUEUE: usize = 16;

/// The service; cheap to clone (all state is shared).
#[derive(Debug, Clone)]
pub struct PlantServer {
    registry: Arc<Registry>,
    shutdown: watch::Receiver<bool>,
    metrics: Arc<Metrics>,
    /// The latency mode, told of every step request (`serve --spin-us`).
    spin: Option<Arc<spin::Spin>>,
}

impl PlantServer {
    /// A service over `registry` that ends its streams when `shutdown` turns true.
    pub fn new(registry: Arc<Registry>, shutdown: watch::Receiver<bool>) -> Self {
        Self {
            registry,
            shutdown,
            metrics: Arc::default(),
            spin: None,
        }
    }

    /// The same service, kicking `spin` at every step request.
    pub fn with_spin(self, spin: Arc<spin::Spin>) -> Self {
        Self {
            spin: Some(spin),
            ..self
        }
    }

    /// What the service has done, for the metrics endpoint.
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    /// The registry of packs.
    pub fn registry(&self) -> &Arc<Registry> {
        &self.registry
    }

    /// Steps a pack for `owner`; the step stops part-way when this future is dropped (the
    /// caller reset the call, or its deadline passed) or the server shuts down, and the
    /// pack then refuses to step until it is reset (see [`Pack::interrupted`]).
    async fn step_pack(
        &self,
        owner: &str,
        req: pb::StepRequest,
    ) -> Result<pb::StepResponse, Status> {
        let started = Instant::now();
        if let Some(spin) = &self.spin {
            spin.kick();
        }
        let slot = self.registry.get(owner, &req.pack_id)?;
        let guard = slot.pack.clone().lock_owned().await;
        if let Some(why) = guard.interrupted() {
            return Err(status::failed_precondition(why));
        }
        let cfg = guard.config();
        let substeps = registry::substeps_per_step(cfg.control_step_s);
        let obs_size = cfg.observation_size();
        let currents = req.charge_current_a;
        let cancel = Arc::new(Cancel::default());
        let _cancel_when_dropped = CancelOnDrop(cancel.clone());
        let metrics = self.metrics.clone();
        let step = move |mut pack: OwnedMutexGuard<Pack>| {
            let result = pack.step_or_cancel(&currents, &cancel);
            if let Ok(None) = result {
                metrics.step_cancelled();
            }
            (result, pack.last_physics_time())
        };
        // A pack that cycles its cells between episodes may run a whole discharge within a
        // step: never on the reactor.
        let cycles = cfg.auto_reset && cfg.life.on_reset == AgeOnReset::Cycle;
        let inline = slot.num_cells * substeps <= INLINE_CELL_SUBSTEPS && !cycles;
        let stepped = async move {
            if inline {
                Ok(step(guard))
            } else {
                on_rayon(move || step(guard)).await
            }
        };
        let (result, physics_time) = tokio::select! {
            stepped = stepped => stepped?,
            _ = until_shutdown(self.shutdown.clone()) => {
                return Err(status::unavailable("server is shutting down: the step was stopped"));
            }
        };
        let result = result
            .map_err(invalid)?
            .ok_or_else(|| status::cancelled("the step was cancelled part-way"))?;
        publish(&slot, &req.pack_id, &result);
        let mut response = convert::step_response(&req.pack_id, obs_size, result);
        let server_time = started.elapsed();
        response.timing = Some(pb::StepTiming {
            server_time_s: server_time.as_secs_f64(),
            physics_time_s: physics_time.as_secs_f64(),
        });
        self.metrics
            .step_answered(owner, slot.num_cells, server_time);
        Ok(response)
    }
}

/// Runs `work` as a job of rayon's pool and resolves with its result.
///
/// The batch steps in parallel on rayon, and off the async reactor. Started from a rayon
/// worker it splits its chunks there directly, so the step costs two hand-offs (to the
/// worker and back) instead of the four of a blocking thread that injects into rayon and
/// waits on it; and the physics clock inside the job runs on a thread already at work.
async fn on_rayon<T: Send + 'static>(
    work: impl FnOnce() -> T + Send + 'static,
) -> Result<T, Status> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    rayon::spawn(move || {
        // rayon aborts the process on a panicking job: catch it and report it instead.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(work));
        // The receiver is gone only when the request was cancelled: nobody to tell.
        let _ = tx.send(result);
    });
    match rx.await {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(panic)) => Err(status::internal(format!(
            "step task panicked: {}",
            panic_message(panic.as_ref())
        ))),
        Err(_) => Err(status::internal("step task vanished without a result")),
    }
}

/// The message of a panic payload, when it carries one.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    payload
        .downcast_ref::<&str>()
        .copied()
        .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
        .unwrap_or("no message")
}

/// The INVALID_ARGUMENT status of a request the plant refused.
fn invalid(e: battery_plant::InvalidRequest) -> Status {
    status::invalid_argument(e.0)
}

/// Resolves once `shutdown` holds true (or its sender is gone).
pub async fn until_shutdown(mut shutdown: watch::Receiver<bool>) {
    while !*shutdown.borrow_and_update() {
        if shutdown.changed().await.is_err() {
            return;
        }
    }
}

fn publish(slot: &Slot, pack_id: &str, r: &battery_plant::StepResult) {
    if slot.telemetry.receiver_count() == 0 {
        return;
    }
    let telemetry = pb::PackTelemetry {
        pack_id: pack_id.to_string(),
        step: r.step,
        rewards: r.rewards.clone(),
        measurements: Some(convert::measurements(r.measurements.clone())),
        faulted_cells: r.faulted.iter().filter(|&&f| f).count() as u32,
    };
    // A send fails only when every watcher has gone: nothing to do.
    let _ = slot.telemetry.send(Arc::new(telemetry));
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl PlantService for PlantServer {
    async fn get_server_info(
        &self,
        _: Request<pb::GetServerInfoRequest>,
    ) -> Result<Response<pb::ServerInfo>, Status> {
        let l = &self.registry.limits;
        Ok(Response::new(pb::ServerInfo {
            version: env!("CARGO_PKG_VERSION").to_string(),
            parameter_sets: battery_model::params::BUILTIN_SETS
                .iter()
                .map(|s| s.to_string())
                .collect(),
            limits: Some(pb::ServerLimits {
                max_cells_per_pack: l.max_cells_per_pack as u32,
                max_packs: l.max_packs as u32,
                max_total_cells: l.max_total_cells as u32,
                max_message_bytes: l.max_message_bytes as u32,
                max_control_step_s: battery_plant::config::MAX_CONTROL_STEP_S,
                idle_timeout_s: l.idle_timeout.as_secs_f64(),
            }),
            observation_modes: [
                pb::ObservationMode::Full,
                pb::ObservationMode::Reduced,
                pb::ObservationMode::Outputs,
            ]
            .iter()
            .map(|m| *m as i32)
            .collect(),
            full_state_size: self.registry.nmc_pouch.state_len() as u32,
            protocol: "battery.v1".to_string(),
            model_forms: vec![
                pb::ModelForm::Paper as i32,
                pb::ModelForm::PybammSpme as i32,
            ],
        }))
    }

    async fn create_pack(
        &self,
        req: Request<pb::CreatePackRequest>,
    ) -> Result<Response<pb::CreatePackResponse>, Status> {
        let caller = auth::caller_of(&req)?;
        let req = req.into_inner();
        self.registry.admit_quota(&caller, req.num_cells as usize)?;
        let num_cells = convert::num_cells(&req).map_err(invalid)?;
        self.registry.admit(num_cells)?;
        let cfg = convert::pack_config(&req, &self.registry.nmc_pouch).map_err(invalid)?;
        self.registry
            .admit_step_work(num_cells, cfg.control_step_s)?;
        // Building thousands of cells (OCV inversion per cell) is real work: not on the
        // reactor, but on rayon's pool like a step, rather than on a blocking thread of its
        // own: a burst of creations started one thread each, and glibc one allocator arena
        // for each of them, which kept its memory after the packs were gone (docs/faults.md).
        let mut pack = on_rayon(move || Pack::new(cfg)).await?.map_err(invalid)?;
        let all: Vec<usize> = (0..pack.num_units()).collect();
        let observations = pack.observations(&all);
        let measurements = convert::measurements(pack.measurements(&all));
        let info_cfg = pack.config().clone();
        let (id, _) = self.registry.insert(&caller, pack)?;
        tracing::info!(pack = %id, owner = %caller.name, cells = num_cells, params = %info_cfg.parameter_set, dt_s = info_cfg.control_step_s, "pack created");
        Ok(Response::new(pb::CreatePackResponse {
            info: Some(convert::pack_info(&id, &info_cfg)),
            observations,
            measurements: Some(measurements),
        }))
    }

    async fn reset_cells(
        &self,
        req: Request<pb::ResetCellsRequest>,
    ) -> Result<Response<pb::ResetCellsResponse>, Status> {
        let caller = auth::caller_of(&req)?;
        let req = req.into_inner();
        let slot = self.registry.get(&caller.name, &req.pack_id)?;
        let spec = convert::initial_spec(req.initial.as_ref()).map_err(invalid)?;
        let age = convert::age_on_reset(req.age, "age").map_err(invalid)?;
        let mut pack = slot.pack.clone().lock_owned().await;
        let cells: Vec<usize> = if req.cells.is_empty() {
            (0..pack.num_units()).collect()
        } else {
            req.cells.iter().map(|&c| c as usize).collect()
        };
        let age = age.unwrap_or(pack.config().life.on_reset);
        if age == AgeOnReset::Cycle {
            // The plant's cycle steps the cells: off the reactor, as a step is.
            let units = cells.clone();
            let (back, result) = on_rayon(move || {
                let result = pack.reset_with_age(&units, spec.as_ref(), age);
                (pack, result)
            })
            .await?;
            pack = back;
            result.map_err(invalid)?;
        } else {
            pack.reset_with_age(&cells, spec.as_ref(), age)
                .map_err(invalid)?;
        }
        let observations = pack.observations(&cells);
        let measurements = convert::measurements(pack.measurements(&cells));
        Ok(Response::new(pb::ResetCellsResponse {
            cells: cells.iter().map(|&c| c as u32).collect(),
            observations,
            measurements: Some(measurements),
        }))
    }

    async fn delete_pack(
        &self,
        req: Request<pb::DeletePackRequest>,
    ) -> Result<Response<pb::DeletePackResponse>, Status> {
        let caller = auth::caller_of(&req)?;
        let id = req.into_inner().pack_id;
        if !self.registry.remove(&caller.name, &id) {
            return Err(registry::not_found(&id));
        }
        tracing::info!(pack = %id, "pack deleted");
        Ok(Response::new(pb::DeletePackResponse {}))
    }

    async fn step(
        &self,
        req: Request<pb::StepRequest>,
    ) -> Result<Response<pb::StepResponse>, Status> {
        let caller = auth::caller_of(&req)?;
        self.step_pack(&caller.name, req.into_inner())
            .await
            .map(Response::new)
    }

    type StepStreamStream = BoxStream<pb::StepResponse>;

    async fn step_stream(
        &self,
        req: Request<Streaming<pb::StepRequest>>,
    ) -> Result<Response<Self::StepStreamStream>, Status> {
        let owner = auth::caller_of(&req)?.name.clone();
        let mut inbound = req.into_inner();
        let (tx, rx) = mpsc::channel(2);
        let svc = self.clone();
        let stop = until_shutdown(self.shutdown.clone());
        tokio::spawn(async move {
            tokio::pin!(stop);
            let mut stepped = HashSet::new();
            let mut abandoned = false;
            loop {
                tokio::select! {
                    _ = &mut stop => {
                        let status = status::unavailable("server is shutting down");
                        svc.metrics.refused(&status);
                        let _ = tx.send(Err(status)).await;
                        break;
                    }
                    msg = inbound.message() => match msg {
                        Ok(Some(req)) => {
                            stepped.insert(req.pack_id.clone());
                            // A client that resets the stream mid-step drops its receiver:
                            // then the step is dropped, and so stopped, with it.
                            let result = tokio::select! {
                                result = svc.step_pack(&owner, req) => svc.metrics.counted(result),
                                _ = tx.closed() => {
                                    abandoned = true;
                                    break;
                                }
                            };
                            let failed = result.is_err();
                            if tx.send(result).await.is_err() {
                                abandoned = true;
                                break;
                            }
                            if failed {
                                break;
                            }
                        }
                        Ok(None) => break,
                        Err(_) => {
                            abandoned = true;
                            break;
                        }
                    }
                }
            }
            if abandoned {
                for id in stepped {
                    if svc.registry.remove(&owner, &id) {
                        tracing::info!(pack = %id, "pack deleted: its stream's client vanished");
                    }
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    type WatchPackStream = BoxStream<pb::PackTelemetry>;

    async fn watch_pack(
        &self,
        req: Request<pb::WatchPackRequest>,
    ) -> Result<Response<Self::WatchPackStream>, Status> {
        let caller = auth::caller_of(&req)?;
        let id = req.into_inner().pack_id;
        let slot = self.registry.get(&caller.name, &id)?;
        let mut updates = slot.telemetry.subscribe();
        drop(slot);
        let (tx, rx) = mpsc::channel(TELEMETRY_QUEUE);
        let stop = until_shutdown(self.shutdown.clone());
        tokio::spawn(async move {
            tokio::pin!(stop);
            loop {
                tokio::select! {
                    _ = &mut stop => break,
                    update = updates.recv() => match update {
                        Ok(t) => {
                            if tx.send(Ok((*t).clone())).await.is_err() {
                                break;
                            }
                        }
                        // A watcher that fell behind skips what it missed.
                        Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
                        // The pack was deleted.
                        Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
                    }
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_rayon_job_returns_its_value_and_a_panic_is_an_internal_error() {
        assert_eq!(on_rayon(|| 6 * 7).await.unwrap(), 42);
        let e = on_rayon(|| -> u32 { panic!("the stepper broke") })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Internal);
        assert!(e.message().contains("the stepper broke"), "{e:?}");
    }
}

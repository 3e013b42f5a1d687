//! What the server has done, in Prometheus' text format on a plain HTTP port
//! (`serve --metrics-addr`): packs and cells held, steps and their latency, refused
//! requests by status code, and each owner's usage.

use super::registry::Registry;
use http_body_util::Full;
use hyper::body::Bytes;
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::TokioIo;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

/// The label of a refusal: its gRPC status code, as tonic names it (`InvalidArgument`).
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct CodeLabel {
    code: String,
}

/// The label of usage: the owner the request is counted against.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct OwnerLabel {
    owner: String,
}

/// The server's counters and gauges, shared by every handler.
#[derive(Debug)]
pub struct Metrics {
    registry: prometheus_client::registry::Registry,
    packs: Gauge,
    cells: Gauge,
    steps: Counter,
    step_seconds: Histogram,
    cancelled_steps: Counter,
    refused: Family<CodeLabel, Counter>,
    owner_steps: Family<OwnerLabel, Counter>,
    owner_cell_steps: Family<OwnerLabel, Counter>,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = prometheus_client::registry::Registry::with_prefix("battery_sim");
        let m = Self {
            packs: Gauge::default(),
            cells: Gauge::default(),
            steps: Counter::default(),
            // 50 us to about 13 s: a one-cell step to the work cap's longest.
            step_seconds: Histogram::new(exponential_buckets(5e-5, 4.0, 10)),
            cancelled_steps: Counter::default(),
            refused: Family::default(),
            owner_steps: Family::default(),
            owner_cell_steps: Family::default(),
            registry: prometheus_client::registry::Registry::default(),
        };
        registry.register("packs", "Packs held", m.packs.clone());
        registry.register("cells", "Cells over all packs held", m.cells.clone());
        registry.register("steps", "Steps answered", m.steps.clone());
        registry.register(
            "step_seconds",
            "Server time per answered step, s",
            m.step_seconds.clone(),
        );
        registry.register(
            "cancelled_steps",
            "Steps stopped part-way: caller gone, deadline passed or shutdown",
            m.cancelled_steps.clone(),
        );
        registry.register(
            "refused_requests",
            "Requests answered with an error status, by gRPC code",
            m.refused.clone(),
        );
        registry.register(
            "owner_steps",
            "Steps answered, by owner",
            m.owner_steps.clone(),
        );
        registry.register(
            "owner_cell_steps",
            "Cell steps answered (cells x steps), by owner",
            m.owner_cell_steps.clone(),
        );
        Self { registry, ..m }
    }
}

impl Metrics {
    /// Counts one answered step of `cells` cells for `owner`, which took `server_time`.
    pub fn step_answered(&self, owner: &str, cells: usize, server_time: Duration) {
        self.steps.inc();
        self.step_seconds.observe(server_time.as_secs_f64());
        let owner = OwnerLabel {
            owner: owner.to_string(),
        };
        self.owner_steps.get_or_create(&owner).inc();
        self.owner_cell_steps
            .get_or_create(&owner)
            .inc_by(cells as u64);
    }

    /// Counts one step stopped part-way.
    pub fn step_cancelled(&self) {
        self.cancelled_steps.inc();
    }

    /// Counts one request answered with `status`.
    pub fn refused(&self, status: &tonic::Status) {
        let code = CodeLabel {
            code: format!("{:?}", status.code()),
        };
        self.refused.get_or_create(&code).inc();
    }

    /// Passes `result` through, counting it when it is an error.
    pub fn counted<T>(&self, result: Result<T, tonic::Status>) -> Result<T, tonic::Status> {
        if let Err(status) = &result {
            self.refused(status);
        }
        result
    }

    /// Everything, in the text format, with the pack and cell gauges read from `packs`.
    pub fn encode(&self, packs: &Registry) -> String {
        self.packs.set(packs.len() as i64);
        self.cells.set(packs.total_cells() as i64);
        let mut text = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut text, &self.registry);
        text
    }
}

/// A gRPC service that counts every response of `inner` whose headers carry an error
/// status: each unary refusal, including those tonic makes before the handler runs (a
/// message over the size limit), and each call refused before its stream starts. An error
/// later in a stream travels in its trailers and is counted where it is sent.
#[derive(Debug, Clone)]
pub struct CountRefusals<S> {
    inner: S,
    metrics: Arc<Metrics>,
}

impl<S> CountRefusals<S> {
    /// `inner`, its refusals counted in `metrics`.
    pub fn new(inner: S, metrics: Arc<Metrics>) -> Self {
        Self { inner, metrics }
    }
}

impl<S: tonic::server::NamedService> tonic::server::NamedService for CountRefusals<S> {
    const NAME: &'static str = S::NAME;
}

impl<S, B> tower::Service<Request<B>> for CountRefusals<S>
where
    S: tower::Service<Request<B>, Response = Response<tonic::body::BoxBody>>,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<S::Response, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), S::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: Request<B>) -> Self::Future {
        let metrics = self.metrics.clone();
        let response = self.inner.call(request);
        Box::pin(async move {
            let response = response.await?;
            let code = response
                .headers()
                .get("grpc-status")
                .map(|v| tonic::Code::from_bytes(v.as_bytes()));
            if let Some(code) = code.filter(|&c| c != tonic::Code::Ok) {
                metrics.refused(&tonic::Status::new(code, ""));
            }
            Ok(response)
        })
    }
}

/// The content type of the text the endpoint serves.
const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// Serves `GET /metrics` on `listener` (HTTP/1) until `stop` resolves.
pub async fn serve_metrics(
    listener: tokio::net::TcpListener,
    metrics: Arc<Metrics>,
    packs: Arc<Registry>,
    stop: impl Future<Output = ()>,
) {
    tokio::pin!(stop);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(e) => {
                    tracing::warn!("metrics endpoint: accept failed: {e}");
                    continue;
                }
            },
            _ = &mut stop => return,
        };
        let (metrics, packs) = (metrics.clone(), packs.clone());
        tokio::spawn(async move {
            let respond = hyper::service::service_fn(move |req: Request<hyper::body::Incoming>| {
                let answer = scrape(&req, &metrics, &packs);
                async move { Ok::<_, std::convert::Infallible>(answer) }
            });
            if let Err(e) = hyper::server::conn::http1::Builder::new()
                .serve_connection(TokioIo::new(stream), respond)
                .await
            {
                tracing::debug!("metrics connection ended: {e}");
            }
        });
    }
}

/// The answer to one HTTP request: the metrics for `GET /metrics`, 404 otherwise.
fn scrape<B>(req: &Request<B>, metrics: &Metrics, packs: &Registry) -> Response<Full<Bytes>> {
    let (status, content_type, body) =
        if req.method() == Method::GET && req.uri().path() == "/metrics" {
            (StatusCode::OK, CONTENT_TYPE, metrics.encode(packs))
        } else {
            (
                StatusCode::NOT_FOUND,
                "text/plain; charset=utf-8",
                "not found: the metrics are at GET /metrics\n".to_string(),
            )
        };
    let mut response = Response::new(Full::new(Bytes::from(body)));
    *response.status_mut() = status;
    response.headers_mut().insert(
        hyper::header::CONTENT_TYPE,
        hyper::header::HeaderValue::from_static(content_type),
    );
    response
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::registry::Limits;

    #[test]
    fn the_text_names_every_metric_with_its_labels() {
        let m = Metrics::default();
        m.step_answered("anonymous", 256, Duration::from_millis(3));
        m.step_cancelled();
        m.refused(&tonic::Status::invalid_argument("NaN"));
        let text = m.encode(&Registry::new(Limits::default()));
        for line in [
            "battery_sim_packs 0",
            "battery_sim_cells 0",
            "battery_sim_steps_total 1",
            "battery_sim_step_seconds_count 1",
            "battery_sim_cancelled_steps_total 1",
            "battery_sim_refused_requests_total{code=\"InvalidArgument\"} 1",
            "battery_sim_owner_steps_total{owner=\"anonymous\"} 1",
            "battery_sim_owner_cell_steps_total{owner=\"anonymous\"} 256",
        ] {
            assert!(text.lines().any(|l| l == line), "no `{line}` in\n{text}");
        }
    }
}

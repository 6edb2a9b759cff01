//! The HTTP side: routes, the bearer token, admission (a bounded pool and queue), the body read
//! under its limits, one log line per request, and the accept loop with header-read timeouts and
//! a graceful stop.

use std::future::Future;
use std::pin::pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use axum::Router;
use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

use crate::service::{Refusal, Service};

/// How long in-flight requests may take to finish after the stop signal.
const DRAIN: Duration = Duration::from_secs(10);

struct App {
    service: Arc<Service>,
    workers: Arc<Semaphore>,
}

fn json_error(status: u16, message: &str) -> Response {
    let code = StatusCode::from_u16(status).unwrap_or(StatusCode::BAD_REQUEST);
    (
        code,
        [(header::CONTENT_TYPE, "application/json")],
        serde_json::json!({ "error": message }).to_string(),
    )
        .into_response()
}

/// Equal byte strings, compared without an early exit.
fn same_token(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Every route but `/healthz` needs the bearer token when the service has one.
async fn auth(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    if let Some(token) = &app.service.token
        && req.uri().path() != "/healthz"
    {
        let given = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .unwrap_or("");
        if !same_token(given.as_bytes(), token.as_bytes()) {
            return json_error(
                401,
                "missing or wrong bearer token (Authorization: Bearer …)",
            );
        }
    }
    next.run(req).await
}

/// One structured line per request on stderr (never a body), and the metrics.
async fn log(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let started = Instant::now();
    let (method, path) = (req.method().to_string(), req.uri().path().to_string());
    let response = next.run(req).await;
    let took = started.elapsed();
    let status = response.status().as_u16();
    app.service.metrics.record(status, took);
    let t = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    eprintln!(
        "{}",
        serde_json::json!({"t": t, "method": method, "path": path, "status": status, "ms": took.as_secs_f64() * 1e3})
    );
    response
}

/// Releases an admission slot when dropped.
struct Admitted<'a>(&'a Service);

impl Drop for Admitted<'_> {
    fn drop(&mut self) {
        self.0.metrics.pending.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Sets the work's cancel flag if the request goes away (the client disconnected) before the
/// answer, and counts it.
struct CancelOnDrop {
    flag: Arc<AtomicBool>,
    done: bool,
    service: Arc<Service>,
}

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        if !self.done {
            self.flag.store(true, Ordering::SeqCst);
            self.service
                .metrics
                .cancelled
                .fetch_add(1, Ordering::Relaxed);
        }
    }
}

async fn predict(State(app): State<Arc<App>>, headers: HeaderMap, body: Body) -> Response {
    let service = &app.service;
    let limits = service.limits;
    // Admission before the body is read: at most workers + queue bodies are held.
    let cap = service.workers + service.queue;
    if service.metrics.pending.fetch_add(1, Ordering::SeqCst) >= cap {
        service.metrics.pending.fetch_sub(1, Ordering::SeqCst);
        let mut r = json_error(
            503,
            &format!("overloaded: {cap} requests are computing or waiting; retry shortly"),
        );
        r.headers_mut()
            .insert(header::RETRY_AFTER, header::HeaderValue::from_static("1"));
        return r;
    }
    let _admitted = Admitted(service);
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok());
    if declared.is_some_and(|n| n > limits.body_bytes) {
        return json_error(
            413,
            &format!(
                "the body is {} bytes, more than the {} this service takes (--max-body-mib)",
                declared.unwrap_or(0),
                limits.body_bytes
            ),
        );
    }
    let bytes = match tokio::time::timeout(
        limits.read_timeout,
        axum::body::to_bytes(body, limits.body_bytes),
    )
    .await
    {
        Err(_) => {
            return json_error(
                408,
                &format!(
                    "the body did not arrive within {:?} (--read-timeout-s)",
                    limits.read_timeout
                ),
            );
        }
        Ok(Err(e)) if format!("{e:?}").contains("LengthLimit") => {
            return json_error(
                413,
                &format!(
                    "the body is more than the {} bytes this service takes (--max-body-mib)",
                    limits.body_bytes
                ),
            );
        }
        Ok(Err(e)) => return json_error(400, &format!("the body could not be read: {e}")),
        Ok(Ok(b)) => b,
    };
    let started = Instant::now();
    let Ok(permit) = app.workers.clone().acquire_owned().await else {
        return json_error(503, "the service is stopping");
    };
    let flag = Arc::new(AtomicBool::new(false));
    let mut guard = CancelOnDrop {
        flag: flag.clone(),
        done: false,
        service: service.clone(),
    };
    let left = limits.deadline.saturating_sub(started.elapsed());
    let work = {
        let service = service.clone();
        let flag = flag.clone();
        tokio::task::spawn_blocking(move || {
            // The permit goes with the work: a cancelled request's worker is free only once its
            // computation has stopped.
            let _permit = permit;
            service.metrics.active.fetch_add(1, Ordering::SeqCst);
            let r = service.predict(&bytes, &flag);
            service.metrics.active.fetch_sub(1, Ordering::SeqCst);
            r
        })
    };
    let outcome = tokio::time::timeout(left, work).await;
    guard.done = true;
    match outcome {
        Err(_) => {
            flag.store(true, Ordering::SeqCst);
            json_error(
                504,
                &format!(
                    "the request ran past its {:?} deadline (--deadline-s)",
                    limits.deadline
                ),
            )
        }
        Ok(Err(e)) => json_error(500, &format!("the worker failed: {e}")),
        Ok(Ok(Err(Refusal { status, message }))) => json_error(status, &message),
        Ok(Ok(Ok(doc))) => (
            StatusCode::OK,
            [(header::CONTENT_TYPE, "application/json")],
            doc,
        )
            .into_response(),
    }
}

async fn models(State(app): State<Arc<App>>) -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        app.service.models_json().to_string(),
    )
        .into_response()
}

async fn metrics(State(app): State<Arc<App>>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        app.service.metrics.render(),
    )
        .into_response()
}

async fn not_found() -> Response {
    json_error(
        404,
        "no such endpoint: POST /v1/predict, GET /v1/models, /healthz, /metrics",
    )
}

/// The routes over a loaded service.
pub fn router(service: Arc<Service>) -> Router {
    let app = Arc::new(App {
        workers: Arc::new(Semaphore::new(service.workers)),
        service,
    });
    Router::new()
        .route("/v1/predict", post(predict))
        .route("/v1/models", get(models))
        .route("/metrics", get(metrics))
        .route("/healthz", get(|| async { "ok\n" }))
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(app.clone(), auth))
        .layer(middleware::from_fn_with_state(app.clone(), log))
        .with_state(app)
}

/// Serves `service` on `listener` until `stop` resolves, then lets the requests in flight
/// finish for up to 10 s. Each connection must send its request header within the read timeout.
pub async fn serve(
    listener: TcpListener,
    service: Arc<Service>,
    stop: impl Future<Output = ()>,
) -> std::io::Result<()> {
    let read_timeout = service.limits.read_timeout;
    let app = router(service);
    let graceful = GracefulShutdown::new();
    let mut stop = pin!(stop);
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let stream = match accepted {
                    Ok((stream, _)) => stream,
                    // Out of file descriptors or the like: breathe, then accept again.
                    Err(_) => {
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                };
                let mut builder = hyper::server::conn::http1::Builder::new();
                builder.timer(TokioTimer::new()).header_read_timeout(read_timeout);
                let conn = builder.serve_connection(
                    TokioIo::new(stream),
                    TowerToHyperService::new(app.clone()),
                );
                let conn = graceful.watch(conn);
                tokio::spawn(async move {
                    let _ = conn.await;
                });
            }
            _ = &mut stop => break,
        }
    }
    drop(listener);
    tokio::select! {
        _ = graceful.shutdown() => {}
        _ = tokio::time::sleep(DRAIN) => {}
    }
    Ok(())
}

/// Resolves on SIGTERM or Ctrl-C.
async fn stop_signal() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    let term = async {
        match &mut term {
            Some(t) => {
                t.recv().await;
            }
            None => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term => {}
    }
}

/// `opde serve`: loads the models, binds `listen` (a line on stderr names the address), serves
/// until SIGTERM or Ctrl-C, then lets the requests in flight finish.
pub fn run(config: &crate::ServeConfig, listen: &str) -> Result<(), crate::ServiceError> {
    let fail = |m: String| crate::ServiceError::Config(m);
    let addr: std::net::SocketAddr = listen.parse().map_err(|_| {
        fail(format!(
            "--listen {listen:?}: expected HOST:PORT, e.g. 127.0.0.1:8080"
        ))
    })?;
    let service = Arc::new(Service::load(config)?);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| fail(format!("cannot start the service's runtime: {e}")))?;
    runtime.block_on(async {
        let listener = TcpListener::bind(addr)
            .await
            .map_err(|e| fail(format!("--listen {addr}: cannot bind: {e}")))?;
        let bound = listener.local_addr().map_err(|e| fail(e.to_string()))?;
        eprintln!(
            "opde serve: listening on http://{bound} ({} model(s); {} worker(s), queue {}; {})",
            config.models.len(),
            config.workers,
            config.queue,
            if config.token.is_some() {
                "bearer token required"
            } else {
                "no token"
            }
        );
        serve(listener, service, stop_signal())
            .await
            .map_err(|e| fail(e.to_string()))?;
        eprintln!("opde serve: stopped");
        Ok(())
    })
}

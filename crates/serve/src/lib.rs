//! `opde serve`: opde as a resident HTTP/JSON service for cells in any language. Models are
//! loaded once; `POST /v1/predict` answers the document `opde predict --json` writes for the
//! same inputs, through the same library calls (`opde-api`). A bounded worker pool and queue
//! (503 with Retry-After beyond them), limits on body, points, poses, time and reads, a bearer
//! token, Prometheus metrics, one log line per request, graceful shutdown on SIGTERM.

mod config;
mod http;
mod metrics;
mod service;

pub use config::{Limits, ServeConfig, read_token_file};
pub use http::{router, run, serve};
pub use metrics::Metrics;
pub use service::{Refusal, Service, ServiceError};

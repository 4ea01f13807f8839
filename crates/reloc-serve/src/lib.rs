//! `reloc serve`: maps loaded once and queries answered over HTTP, for the phones, headsets
//! and robots that need a pose at run time.
//!
//! - `POST /v1/maps/{name}/localize`: a JPEG or PNG (the body, with `fx, fy, cx, cy` or a
//!   COLMAP `camera` line in the URL; or `multipart/form-data` with `image` and `intrinsics`
//!   (JSON) parts) → the pose, the NN names, the status and the time split
//!   ([`response::LocalizeReply`]).
//! - `GET /v1/maps`, `GET /health`, `GET /metrics` (Prometheus text).
//!
//! The localisation runs on a bounded worker pool ([`pool`]); a full queue is `503` with
//! `Retry-After`. Every refusal is a JSON body naming the field ([`request::Refusal`]).
//! `docs/serve.openapi.yaml` describes the API; the tests check the server against it.
//! The localizer is the one `reloc localize` and the Python package use
//! ([`reloc_pipeline::localizer`]): the same map and query give the same pose.

pub mod config;
pub mod load;
pub mod maps;
pub mod metrics;
pub mod pool;
pub mod request;
pub mod response;
mod server;

pub use config::ServeConfig;
pub use maps::{LoadedMap, MapInfo};
pub use server::{Server, ROUTES};

/// What can stop the server from starting.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("serve: {0}")]
    Config(String),
    #[error("serve: {0}: {1}")]
    Io(String, #[source] std::io::Error),
}

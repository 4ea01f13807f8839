//! The service's settings: one documented struct, serialisable, with defaults that suit a
//! 2-core machine serving one phone or robot fleet on loopback.

use std::net::SocketAddr;

use serde::{Deserialize, Serialize};

/// How `reloc serve` listens, queues and guards itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServeConfig {
    /// The address to listen on (`127.0.0.1:8080`: loopback only; port 0 picks a free one).
    pub listen: SocketAddr,
    /// Localisation workers: queries localised at once (each uses the cores through rayon).
    pub workers: usize,
    /// Queries waiting for a worker beyond those being localised; one more is answered `503`
    /// with `Retry-After` (0: only idle workers take queries, the lowest latency under load).
    pub max_queue: usize,
    /// Queued queries of one map a worker localises together (one batched call, the same
    /// answers; 1: one at a time). Measured on 2 cores (BENCHMARKS.md): batches of 4 gave no
    /// more answers per second and 6x the median latency, hence 1.
    pub max_batch: usize,
    /// The largest request body (bytes); a larger one is answered `413`.
    pub max_image_bytes: usize,
    /// The largest image (width × height, pixels), read from its header before any pixel is
    /// decoded: a small file that would decode to gigabytes (a decompression bomb) is `413`.
    pub max_image_pixels: u64,
    /// The smallest side of a query image (pixels); a smaller one is `400`.
    pub min_image_side: u32,
    /// The bearer token every request must carry (`Authorization: Bearer …`); `None`: none.
    #[serde(skip_serializing)]
    pub token: Option<String>,
    /// Seconds a client may take to send its request headers (slow-drip clients are dropped).
    pub header_timeout_secs: f64,
    /// Seconds a client may take to send its request body (`408` after).
    pub body_timeout_secs: f64,
    /// Seconds the graceful stop waits for queries in flight.
    pub drain_timeout_secs: f64,
    /// The `Retry-After` of a `503` (seconds).
    pub retry_after_secs: u32,
    /// Connections served at once; more wait to be accepted.
    pub max_connections: usize,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 8080)),
            workers: 2,
            max_queue: 2,
            max_batch: 1,
            max_image_bytes: 16 << 20,
            max_image_pixels: 40_000_000,
            min_image_side: 16,
            token: None,
            header_timeout_secs: 10.0,
            body_timeout_secs: 30.0,
            drain_timeout_secs: 30.0,
            retry_after_secs: 1,
            max_connections: 256,
        }
    }
}

impl ServeConfig {
    /// The settings checked: at least one worker, positive finite timeouts.
    pub fn validate(&self) -> Result<(), crate::ServeError> {
        let bad =
            |field: &str, why: String| Err(crate::ServeError::Config(format!("{field}: {why}")));
        if self.workers == 0 {
            return bad("workers", "must be at least 1".into());
        }
        for (field, v) in [
            ("header_timeout_secs", self.header_timeout_secs),
            ("body_timeout_secs", self.body_timeout_secs),
            ("drain_timeout_secs", self.drain_timeout_secs),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 86_400.0) {
                return bad(
                    field,
                    format!("{v} is not a number of seconds in (0, 86400]"),
                );
            }
        }
        if self.max_connections == 0 {
            return bad("max_connections", "must be at least 1".into());
        }
        if self.max_image_bytes == 0 || self.max_image_pixels == 0 {
            return bad(
                "max_image_bytes / max_image_pixels",
                "must be positive".into(),
            );
        }
        if let Some(t) = &self.token {
            if t.trim().is_empty() {
                return bad("token", "is empty".into());
            }
        }
        Ok(())
    }

    /// Whether the listening address is reachable only from this machine.
    pub fn loopback_only(&self) -> bool {
        self.listen.ip().is_loopback()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_json_without_the_token() {
        let c = ServeConfig {
            token: Some("secret".into()),
            ..Default::default()
        };
        c.validate().unwrap();
        assert!(c.loopback_only());
        let json = serde_json::to_string(&c).unwrap();
        assert!(!json.contains("secret"), "{json}");
        let back: ServeConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back.token, None);
        assert_eq!(back.workers, 2);
    }

    #[test]
    fn bad_settings_name_their_field() {
        let e = ServeConfig {
            workers: 0,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("workers"), "{e}");
        let e = ServeConfig {
            body_timeout_secs: f64::NAN,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("body_timeout_secs"), "{e}");
        // So large that `Duration::from_secs_f64` would panic on every request.
        let e = ServeConfig {
            drain_timeout_secs: 1e20,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("drain_timeout_secs"), "{e}");
    }
}

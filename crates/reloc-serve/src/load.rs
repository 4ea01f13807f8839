//! The load generator of `reloc bench serve`: `clients` threads each sending queries one after
//! another to a running server for a fixed time (and at most a fixed count), recording every
//! status and the latency of the answered ones, and the server's resident memory from
//! `/metrics` once a second. A client refused with `503` waits the `Retry-After` it was given
//! (at most 5 s), as a well-behaved client does.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use reloc_geometry::PinholeCamera;
use serde::Serialize;

/// One query as the clients send it: the image file's bytes and its intrinsics.
#[derive(Clone, Debug)]
pub struct LoadQuery {
    pub name: String,
    pub body: Vec<u8>,
    /// `image/png` or `image/jpeg`.
    pub content_type: String,
    pub camera: PinholeCamera,
}

/// How hard and how long.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// `http://HOST:PORT`.
    pub base_url: String,
    pub map: String,
    pub token: Option<String>,
    pub clients: usize,
    pub duration_secs: f64,
    /// Stop after this many requests in all (`None`: only the duration bounds the run).
    pub max_requests: Option<u64>,
    /// A request's own time limit (seconds).
    pub timeout_secs: f64,
}

/// Latency percentiles (milliseconds; nearest rank).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Percentiles {
    pub count: usize,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
    pub mean: f64,
}

impl Percentiles {
    pub fn of(mut ms: Vec<f64>) -> Self {
        if ms.is_empty() {
            return Self::default();
        }
        ms.sort_by(f64::total_cmp);
        let rank = |p: f64| ms[((p * ms.len() as f64).ceil() as usize).clamp(1, ms.len()) - 1];
        Self {
            count: ms.len(),
            p50: rank(0.50),
            p90: rank(0.90),
            p99: rank(0.99),
            max: ms[ms.len() - 1],
            mean: ms.iter().sum::<f64>() / ms.len() as f64,
        }
    }
}

/// What a load run saw.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LoadReport {
    pub clients: usize,
    pub wall_secs: f64,
    pub requests: u64,
    /// HTTP status → requests.
    pub statuses: BTreeMap<u16, u64>,
    /// Answer status of the `200`s (`refined`, `regressed`, `retrieval`, `failed`) → queries.
    pub answers: BTreeMap<String, u64>,
    /// Requests that got no HTTP answer (refused connection, reset, timeout).
    pub transport_errors: u64,
    /// The first of those, or of the unexpected statuses (neither 200 nor 503), said.
    pub first_error: Option<String>,
    /// Latency of the `200` answers.
    pub answered_ms: Percentiles,
    /// Latency of the `503` refusals.
    pub refused_ms: Percentiles,
    /// `200` answers per second of wall time.
    pub answers_per_sec: f64,
    /// The server's resident memory (MB) sampled once a second: first, last and largest
    /// sample, and the samples.
    pub rss_mb_first: Option<f64>,
    pub rss_mb_last: Option<f64>,
    pub rss_mb_max: Option<f64>,
    pub rss_mb: Vec<f64>,
}

impl LoadReport {
    /// Requests answered neither `200` nor `503`, and requests with no answer.
    pub fn errors(&self) -> u64 {
        self.transport_errors
            + self
                .statuses
                .iter()
                .filter(|(s, _)| !matches!(s, 200 | 503))
                .map(|(_, n)| n)
                .sum::<u64>()
    }
}

/// The URL a query is sent to (intrinsics and name as query parameters).
pub fn query_url(base_url: &str, map: &str, q: &LoadQuery) -> String {
    let c = &q.camera;
    let params = serde_urlencoded::to_string([
        ("fx", c.fx.to_string()),
        ("fy", c.fy.to_string()),
        ("cx", c.cx.to_string()),
        ("cy", c.cy.to_string()),
        ("name", q.name.clone()),
    ])
    .unwrap_or_default();
    format!(
        "{}/v1/maps/{map}/localize?{params}",
        base_url.trim_end_matches('/')
    )
}

fn agent(timeout_secs: f64) -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs_f64(timeout_secs)))
        .build()
        .into()
}

/// The server's resident memory (MB) from its `/metrics`.
pub fn server_rss_mb(agent: &ureq::Agent, base_url: &str, token: Option<&str>) -> Option<f64> {
    let mut req = agent.get(format!("{}/metrics", base_url.trim_end_matches('/')));
    if let Some(t) = token {
        req = req.header("Authorization", format!("Bearer {t}"));
    }
    let text = req.call().ok()?.body_mut().read_to_string().ok()?;
    crate::metrics::sample(&text, "process_resident_memory_bytes", "").map(|b| b / 1e6)
}

#[derive(Default)]
struct Tally {
    statuses: BTreeMap<u16, u64>,
    answers: BTreeMap<String, u64>,
    transport_errors: u64,
    first_error: Option<String>,
    answered_ms: Vec<f64>,
    refused_ms: Vec<f64>,
}

/// Runs the load (see the module's documentation); `queries` are sent round robin, each
/// client starting at its own offset.
pub fn run(opts: &LoadOptions, queries: &[LoadQuery]) -> LoadReport {
    let tally = Mutex::new(Tally::default());
    let sent = AtomicU64::new(0);
    let done = Arc::new(AtomicBool::new(false));
    let rss = Mutex::new(Vec::new());
    let deadline = Instant::now() + Duration::from_secs_f64(opts.duration_secs);
    let t0 = Instant::now();
    std::thread::scope(|s| {
        // The memory sampler.
        {
            let done = Arc::clone(&done);
            let rss = &rss;
            s.spawn(move || {
                let agent = agent(5.0);
                while !done.load(Ordering::SeqCst) {
                    if let Some(mb) = server_rss_mb(&agent, &opts.base_url, opts.token.as_deref()) {
                        rss.lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner)
                            .push(mb);
                    }
                    for _ in 0..10 {
                        if done.load(Ordering::SeqCst) {
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            });
        }
        let clients: Vec<_> = (0..opts.clients.max(1))
            .map(|c| {
                let tally = &tally;
                let sent = &sent;
                s.spawn(move || {
                    let agent = agent(opts.timeout_secs);
                    let mut i = c * 7;
                    while Instant::now() < deadline && !queries.is_empty() {
                        let n = sent.fetch_add(1, Ordering::SeqCst);
                        if opts.max_requests.is_some_and(|m| n >= m) {
                            break;
                        }
                        let q = &queries[i % queries.len()];
                        i += 1;
                        let mut req = agent
                            .post(query_url(&opts.base_url, &opts.map, q))
                            .header("Content-Type", &q.content_type);
                        if let Some(t) = &opts.token {
                            req = req.header("Authorization", format!("Bearer {t}"));
                        }
                        let t = Instant::now();
                        let result = req.send(&q.body[..]).and_then(|mut r| {
                            let status = r.status().as_u16();
                            let retry_after = r
                                .headers()
                                .get("retry-after")
                                .and_then(|v| v.to_str().ok())
                                .and_then(|v| v.trim().parse::<f64>().ok())
                                .filter(|v| v.is_finite());
                            r.body_mut()
                                .read_to_string()
                                .map(|b| (status, b, retry_after))
                        });
                        let ms = t.elapsed().as_secs_f64() * 1e3;
                        let mut tl = tally
                            .lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner);
                        match result {
                            Ok((status, body, retry_after)) => {
                                *tl.statuses.entry(status).or_default() += 1;
                                match status {
                                    200 => {
                                        tl.answered_ms.push(ms);
                                        let st = serde_json::from_str::<serde_json::Value>(&body)
                                            .ok()
                                            .and_then(|v| v["status"].as_str().map(str::to_string))
                                            .unwrap_or_else(|| "unreadable".into());
                                        *tl.answers.entry(st).or_default() += 1;
                                    }
                                    503 => {
                                        tl.refused_ms.push(ms);
                                        drop(tl);
                                        // As a well-behaved client: wait Retry-After (at most
                                        // 5 s, and not past the end of the run).
                                        let wait = retry_after.unwrap_or(1.0).clamp(0.0, 5.0);
                                        let left =
                                            deadline.saturating_duration_since(Instant::now());
                                        std::thread::sleep(Duration::from_secs_f64(wait).min(left));
                                    }
                                    _ => {
                                        if tl.first_error.is_none() {
                                            tl.first_error = Some(format!(
                                                "{status}: {}",
                                                body.chars().take(300).collect::<String>()
                                            ));
                                        }
                                    }
                                }
                            }
                            Err(e) => {
                                tl.transport_errors += 1;
                                if tl.first_error.is_none() {
                                    tl.first_error = Some(e.to_string());
                                }
                                drop(tl);
                                // No server (restarting, say): retry, without spinning.
                                std::thread::sleep(Duration::from_millis(100));
                            }
                        }
                    }
                })
            })
            .collect();
        for c in clients {
            let _ = c.join();
        }
        done.store(true, Ordering::SeqCst);
    });
    let wall_secs = t0.elapsed().as_secs_f64();
    let tl = tally
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let rss = rss
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let answered = tl.answered_ms.len();
    LoadReport {
        clients: opts.clients,
        wall_secs,
        requests: tl.statuses.values().sum::<u64>() + tl.transport_errors,
        statuses: tl.statuses,
        answers: tl.answers,
        transport_errors: tl.transport_errors,
        first_error: tl.first_error,
        answered_ms: Percentiles::of(tl.answered_ms),
        refused_ms: Percentiles::of(tl.refused_ms),
        answers_per_sec: answered as f64 / wall_secs.max(1e-9),
        rss_mb_first: rss.first().copied(),
        rss_mb_last: rss.last().copied(),
        rss_mb_max: rss.iter().copied().reduce(f64::max),
        rss_mb: rss,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let p = Percentiles::of((1..=100).map(f64::from).collect());
        assert_eq!((p.p50, p.p90, p.p99, p.max), (50.0, 90.0, 99.0, 100.0));
        assert!((p.mean - 50.5).abs() < 1e-12);
        let p = Percentiles::of(vec![7.0]);
        assert_eq!((p.p50, p.p99), (7.0, 7.0));
        assert_eq!(Percentiles::of(vec![]).count, 0);
    }

    #[test]
    fn the_url_carries_exact_intrinsics_and_an_encoded_name() {
        let q = LoadQuery {
            name: "seq 1/frame&2.png".into(),
            body: Vec::new(),
            content_type: "image/png".into(),
            camera: PinholeCamera::new(640, 360, 500.125, 500.0, 319.5, 179.5).unwrap(),
        };
        let url = query_url("http://127.0.0.1:8080/", "street", &q);
        assert_eq!(
            url,
            "http://127.0.0.1:8080/v1/maps/street/localize?fx=500.125&fy=500&cx=319.5&cy=179.5&name=seq+1%2Fframe%262.png"
        );
    }
}

//! Request counts, the latency histogram, queue depth and the process's memory, in the
//! Prometheus text exposition format (`GET /metrics`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::atomic::Ordering;
use std::sync::Mutex;

use crate::pool::Gauges;

/// Upper bounds of the latency histogram's buckets (seconds).
pub const LATENCY_BUCKETS_SECS: [f64; 12] = [
    0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

#[derive(Default)]
struct Histogram {
    /// Counts per bucket (not cumulative), the last one past every bound.
    counts: [u64; LATENCY_BUCKETS_SECS.len() + 1],
    sum_secs: f64,
    count: u64,
}

impl Histogram {
    fn observe(&mut self, secs: f64) {
        let i = LATENCY_BUCKETS_SECS
            .iter()
            .position(|&b| secs <= b)
            .unwrap_or(LATENCY_BUCKETS_SECS.len());
        self.counts[i] += 1;
        self.sum_secs += secs;
        self.count += 1;
    }
}

#[derive(Default)]
struct Inner {
    /// (route, status) → requests.
    requests: BTreeMap<(String, u16), u64>,
    /// route → latency of its requests.
    latency: BTreeMap<String, Histogram>,
    /// (map, status of the answer) → queries.
    answers: BTreeMap<(String, String), u64>,
}

/// The server's counters.
#[derive(Default)]
pub struct Metrics {
    inner: Mutex<Inner>,
}

impl Metrics {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// One request answered: its route (the matched path pattern), status and latency.
    pub fn request(&self, route: &str, status: u16, secs: f64) {
        let mut m = self.lock();
        *m.requests.entry((route.to_string(), status)).or_default() += 1;
        m.latency
            .entry(route.to_string())
            .or_default()
            .observe(secs);
    }

    /// One query answered on `map` with `status` (`refined`, `regressed`, `retrieval`, `failed`).
    pub fn answer(&self, map: &str, status: &str) {
        *self
            .lock()
            .answers
            .entry((map.to_string(), status.to_string()))
            .or_default() += 1;
    }

    /// Requests answered with `status` on `route` so far.
    pub fn count(&self, route: &str, status: u16) -> u64 {
        self.lock()
            .requests
            .get(&(route.to_string(), status))
            .copied()
            .unwrap_or(0)
    }

    /// The exposition text.
    pub fn render(&self, gauges: &Gauges, workers: usize, maps: usize, uptime_secs: f64) -> String {
        let m = self.lock();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# HELP reloc_requests_total HTTP requests answered, by route and status."
        );
        let _ = writeln!(s, "# TYPE reloc_requests_total counter");
        for ((route, status), n) in &m.requests {
            let _ = writeln!(
                s,
                "reloc_requests_total{{route=\"{}\",status=\"{status}\"}} {n}",
                escape(route)
            );
        }
        let _ = writeln!(
            s,
            "# HELP reloc_request_duration_seconds Time from the request's headers to its answer."
        );
        let _ = writeln!(s, "# TYPE reloc_request_duration_seconds histogram");
        for (route, h) in &m.latency {
            let route = escape(route);
            let mut cumulative = 0;
            for (i, b) in LATENCY_BUCKETS_SECS.iter().enumerate() {
                cumulative += h.counts[i];
                let _ = writeln!(
                    s,
                    "reloc_request_duration_seconds_bucket{{route=\"{route}\",le=\"{b}\"}} {cumulative}"
                );
            }
            let _ = writeln!(
                s,
                "reloc_request_duration_seconds_bucket{{route=\"{route}\",le=\"+Inf\"}} {}",
                h.count
            );
            let _ = writeln!(
                s,
                "reloc_request_duration_seconds_sum{{route=\"{route}\"}} {}",
                h.sum_secs
            );
            let _ = writeln!(
                s,
                "reloc_request_duration_seconds_count{{route=\"{route}\"}} {}",
                h.count
            );
        }
        let _ = writeln!(
            s,
            "# HELP reloc_answers_total Queries answered, by map and answer status."
        );
        let _ = writeln!(s, "# TYPE reloc_answers_total counter");
        for ((map, status), n) in &m.answers {
            let _ = writeln!(
                s,
                "reloc_answers_total{{map=\"{}\",status=\"{status}\"}} {n}",
                escape(map)
            );
        }
        let gauge = |s: &mut String, name: &str, help: &str, v: f64| {
            let _ = writeln!(s, "# HELP {name} {help}");
            let _ = writeln!(s, "# TYPE {name} gauge");
            let _ = writeln!(s, "{name} {v}");
        };
        gauge(
            &mut s,
            "reloc_queue_depth",
            "Queries waiting for a worker.",
            gauges.queued.load(Ordering::SeqCst) as f64,
        );
        gauge(
            &mut s,
            "reloc_workers_busy",
            "Queries being localised.",
            gauges.busy.load(Ordering::SeqCst) as f64,
        );
        gauge(
            &mut s,
            "reloc_workers",
            "Localisation workers.",
            workers as f64,
        );
        gauge(&mut s, "reloc_maps", "Maps loaded.", maps as f64);
        let _ = writeln!(
            s,
            "# HELP reloc_abandoned_total Queries whose client left before a worker took them."
        );
        let _ = writeln!(s, "# TYPE reloc_abandoned_total counter");
        let _ = writeln!(
            s,
            "reloc_abandoned_total {}",
            gauges.abandoned.load(Ordering::SeqCst)
        );
        gauge(
            &mut s,
            "process_uptime_seconds",
            "Seconds since the server started.",
            uptime_secs,
        );
        if let Some(rss) = resident_bytes() {
            gauge(
                &mut s,
                "process_resident_memory_bytes",
                "Resident memory size in bytes.",
                rss as f64,
            );
        }
        s
    }
}

/// The process's resident memory (bytes), from `/proc/self/statm` (Linux; `None` elsewhere).
pub fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// A label value escaped for the exposition format.
fn escape(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// The value of the sample `name` with exactly the labels `labels` (e.g. `route="/health"`) in
/// an exposition text (for tests and the load generator).
pub fn sample(text: &str, name: &str, labels: &str) -> Option<f64> {
    let key = if labels.is_empty() {
        name.to_string()
    } else {
        format!("{name}{{{labels}}}")
    };
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(&key)?.strip_prefix(' ')?.trim().parse().ok())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_histogram_is_cumulative_and_counts_match() {
        let m = Metrics::default();
        for secs in [0.004, 0.2, 0.2, 40.0] {
            m.request("/v1/maps/{name}/localize", 200, secs);
        }
        m.request("/health", 200, 0.001);
        m.answer("street", "refined");
        let text = m.render(&Gauges::default(), 2, 1, 3.0);
        let route = "route=\"/v1/maps/{name}/localize\"";
        assert_eq!(
            sample(
                &text,
                "reloc_requests_total",
                &format!("{route},status=\"200\"")
            ),
            Some(4.0)
        );
        assert_eq!(
            sample(
                &text,
                "reloc_request_duration_seconds_bucket",
                &format!("{route},le=\"0.005\"")
            ),
            Some(1.0)
        );
        // 0.2 s falls in the 0.25 bucket: 1 + 2 by then.
        assert_eq!(
            sample(
                &text,
                "reloc_request_duration_seconds_bucket",
                &format!("{route},le=\"0.25\"")
            ),
            Some(3.0)
        );
        assert_eq!(
            sample(
                &text,
                "reloc_request_duration_seconds_bucket",
                &format!("{route},le=\"30\"")
            ),
            Some(3.0)
        );
        assert_eq!(
            sample(
                &text,
                "reloc_request_duration_seconds_bucket",
                &format!("{route},le=\"+Inf\"")
            ),
            Some(4.0)
        );
        let sum = sample(&text, "reloc_request_duration_seconds_sum", route).unwrap();
        assert!((sum - 40.404).abs() < 1e-9, "{sum}");
        assert_eq!(
            sample(
                &text,
                "reloc_answers_total",
                "map=\"street\",status=\"refined\""
            ),
            Some(1.0)
        );
        assert_eq!(sample(&text, "reloc_workers", ""), Some(2.0));
        assert_eq!(sample(&text, "reloc_queue_depth", ""), Some(0.0));
    }
}

//! The bounded worker pool: the localisation runs on its own threads, so that the network side
//! (tokio) never blocks on a query. A query beyond the workers and the queue is refused at
//! once (the caller answers `503`), never left to wait without bound.

use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use reloc_pipeline::localizer::{Answer, Query};
use tokio::sync::oneshot;

use crate::maps::LoadedMap;

/// What a worker sends back: the answer or why there is none, and the seconds the query waited
/// in the queue.
pub struct Done {
    pub result: Result<Answer, Failure>,
    pub queue_secs: f64,
}

/// Why a query has no answer.
#[derive(Debug)]
pub enum Failure {
    /// The localizer's error for this query (the client's `200`, `status: failed`).
    Unlocalisable(String),
    /// A panic in the localizer, caught (the client's `500`).
    Internal(String),
}

struct Job {
    map: Arc<LoadedMap>,
    query: Query,
    queued_at: Instant,
    reply: oneshot::Sender<Done>,
}

/// Why a query was not taken.
#[derive(Debug, PartialEq, Eq)]
pub enum Refused {
    /// Every worker busy and the queue full.
    Full,
    /// The pool is stopping.
    Closed,
}

/// Counts the pool's state (for `/health` and `/metrics`).
#[derive(Default)]
pub struct Gauges {
    /// Queries waiting for a worker.
    pub queued: AtomicUsize,
    /// Queries being localised.
    pub busy: AtomicUsize,
    /// Queries whose client was gone before a worker took them (not localised).
    pub abandoned: AtomicUsize,
}

pub struct Pool {
    tx: Mutex<Option<SyncSender<Job>>>,
    pub gauges: Arc<Gauges>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    pub workers: usize,
}

impl Pool {
    /// `workers` threads and a queue of `max_queue` waiting queries; a worker takes up to
    /// `max_batch` queued queries of one map at once (one `localize_many` call: the answers are
    /// those of one call per query, computed together).
    pub fn new(workers: usize, max_queue: usize, max_batch: usize) -> std::io::Result<Self> {
        let (tx, rx) = sync_channel::<Job>(max_queue);
        let rx = Arc::new(Mutex::new(rx));
        let gauges = Arc::new(Gauges::default());
        let mut threads = Vec::with_capacity(workers);
        for i in 0..workers {
            let rx = Arc::clone(&rx);
            let gauges = Arc::clone(&gauges);
            threads.push(
                std::thread::Builder::new()
                    .name(format!("reloc-worker-{i}"))
                    .spawn(move || work(&rx, &gauges, max_batch.max(1)))?,
            );
        }
        Ok(Self {
            tx: Mutex::new(Some(tx)),
            gauges,
            threads: Mutex::new(threads),
            workers,
        })
    }

    /// Queues `query` against `map`; the answer comes on the returned receiver.
    pub fn submit(
        &self,
        map: Arc<LoadedMap>,
        query: Query,
    ) -> Result<oneshot::Receiver<Done>, Refused> {
        let (reply, rx) = oneshot::channel();
        let tx = self
            .tx
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
            .ok_or(Refused::Closed)?;
        self.gauges.queued.fetch_add(1, Ordering::SeqCst);
        let job = Job {
            map,
            query,
            queued_at: Instant::now(),
            reply,
        };
        match tx.try_send(job) {
            Ok(()) => Ok(rx),
            Err(e) => {
                self.gauges.queued.fetch_sub(1, Ordering::SeqCst);
                Err(match e {
                    TrySendError::Full(_) => Refused::Full,
                    TrySendError::Disconnected(_) => Refused::Closed,
                })
            }
        }
    }

    /// Whether nothing is queued or being localised.
    pub fn idle(&self) -> bool {
        self.gauges.queued.load(Ordering::SeqCst) == 0
            && self.gauges.busy.load(Ordering::SeqCst) == 0
    }

    /// Refuses new queries, lets the workers finish those queued, and waits for them.
    pub fn close(&self) {
        drop(
            self.tx
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .take(),
        );
        let threads = std::mem::take(
            &mut *self
                .threads
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        );
        for t in threads {
            let _ = t.join();
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.close();
    }
}

/// A worker: takes queued queries until the pool closes, up to `max_batch` of one map at a
/// time. A query whose client has gone is skipped; an error or a panic in the localizer
/// becomes that query's error (a batch that fails is retried one query at a time, so that one
/// bad query fails alone), and the worker goes on.
fn work(rx: &Mutex<Receiver<Job>>, gauges: &Gauges, max_batch: usize) {
    loop {
        let batch = {
            let rx = rx.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            let Ok(first) = rx.recv() else { return };
            let mut batch = vec![first];
            while batch.len() < max_batch {
                match rx.try_recv() {
                    Ok(job) => batch.push(job),
                    Err(_) => break,
                }
            }
            batch
        };
        // Busy from the moment they leave the queue (so that `idle` never misses them).
        gauges.busy.fetch_add(batch.len(), Ordering::SeqCst);
        gauges.queued.fetch_sub(batch.len(), Ordering::SeqCst);
        let (live, gone): (Vec<Job>, Vec<Job>) =
            batch.into_iter().partition(|j| !j.reply.is_closed());
        gauges.abandoned.fetch_add(gone.len(), Ordering::SeqCst);
        gauges.busy.fetch_sub(gone.len(), Ordering::SeqCst);
        // Jobs of one map together, in arrival order.
        let mut groups: Vec<Vec<Job>> = Vec::new();
        for job in live {
            match groups.iter_mut().find(|g| Arc::ptr_eq(&g[0].map, &job.map)) {
                Some(g) => g.push(job),
                None => groups.push(vec![job]),
            }
        }
        for group in groups {
            let waited: Vec<f64> = group
                .iter()
                .map(|j| j.queued_at.elapsed().as_secs_f64())
                .collect();
            let results = localize_group(&group);
            gauges.busy.fetch_sub(group.len(), Ordering::SeqCst);
            for ((job, result), queue_secs) in group.into_iter().zip(results).zip(waited) {
                let _ = job.reply.send(Done { result, queue_secs });
            }
        }
    }
}

/// The answers of a group of jobs of one map: one `localize_many` call, or one call per query
/// when that fails.
fn localize_group(group: &[Job]) -> Vec<Result<Answer, Failure>> {
    let localizer = &group[0].map.localizer;
    if group.len() > 1 {
        let queries: Vec<Query> = group.iter().map(|j| j.query.clone()).collect();
        let many = guarded(|| {
            localizer
                .localize_many(&queries, None, &reloc_pipeline::Silent)
                .map(|(answers, _)| answers)
        });
        if let Ok(answers) = many {
            if answers.len() == group.len() {
                return answers.into_iter().map(Ok).collect();
            }
        }
    }
    group
        .iter()
        .map(|j| guarded(|| localizer.localize(&j.query)))
        .collect()
}

/// `f`'s result, its error said, a panic caught and said.
fn guarded<T>(f: impl FnOnce() -> reloc_pipeline::Result<T>) -> Result<T, Failure> {
    match std::panic::catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(Failure::Unlocalisable(e.to_string())),
        Err(panic) => Err(Failure::Internal(format!(
            "internal error: {}",
            panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("the localizer panicked")
        ))),
    }
}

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

/// What a worker sends back: the answer (or the localizer's error, or a panic's message) and
/// the seconds the query waited in the queue.
pub struct Done {
    pub result: Result<Answer, String>,
    pub queue_secs: f64,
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
    /// `workers` threads and a queue of `max_queue` waiting queries.
    pub fn new(workers: usize, max_queue: usize) -> std::io::Result<Self> {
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
                    .spawn(move || work(&rx, &gauges))?,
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

/// A worker: takes queued queries until the pool closes. A query whose client has gone is
/// skipped; a panic in the localizer becomes that query's error, and the worker goes on.
fn work(rx: &Mutex<Receiver<Job>>, gauges: &Gauges) {
    loop {
        let job = {
            let rx = rx.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            rx.recv()
        };
        let Ok(job) = job else { return };
        gauges.queued.fetch_sub(1, Ordering::SeqCst);
        if job.reply.is_closed() {
            gauges.abandoned.fetch_add(1, Ordering::SeqCst);
            continue;
        }
        gauges.busy.fetch_add(1, Ordering::SeqCst);
        let queue_secs = job.queued_at.elapsed().as_secs_f64();
        let result =
            std::panic::catch_unwind(AssertUnwindSafe(|| job.map.localizer.localize(&job.query)));
        let result = match result {
            Ok(Ok(answer)) => Ok(answer),
            Ok(Err(e)) => Err(e.to_string()),
            Err(panic) => Err(format!(
                "internal error: {}",
                panic
                    .downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| panic.downcast_ref::<&str>().copied())
                    .unwrap_or("the localizer panicked")
            )),
        };
        gauges.busy.fetch_sub(1, Ordering::SeqCst);
        let _ = job.reply.send(Done { result, queue_secs });
    }
}

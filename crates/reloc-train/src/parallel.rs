//! Data-parallel training: one model replica per device, and per machine, each step's batch
//! split across them, the gradients summed with burn-collective's all-reduce.
//!
//! * Peers: every device of every node is one peer; peer `g = rank × devices + d` trains on
//!   [`shard_range`]`(B, peers, g)` of each batch. Every node draws the same batches (same seed,
//!   same data), so no sample crosses the network: only gradients do.
//! * The loss of a shard is normalised by the weight of the *whole* batch (Eq. 3's mean, see
//!   [`crate::loss::pose_loss_over`]), so the all-reduced **sum** of the shards' gradients is
//!   the whole batch's gradient, whatever the shard sizes. Every replica then takes the same
//!   Adam step from the same state, so the replicas stay equal without a broadcast.
//! * The engine: burn-collective 0.21 (the local server reduces between threads with a tree,
//!   the global orchestrator between machines with a ring; `reloc orchestrator` starts one).
//!   burn-collective's last release is built on burn 0.21's backend crates, so the gradients of
//!   a step are flattened into one host buffer, reduced on its flex backend, and put back: one
//!   all-reduce per step (a single bucket), a copy each way. burn 0.22's built-in successor
//!   (`burn::tensor::distributed`) reduces on CUDA devices only and not across machines.
//! * BatchNorm: each replica's BatchNorm normalises with its own shard's statistics (as
//!   PyTorch's DDP without SyncBatchNorm), so N devices with B/N samples each equal one device
//!   with B samples only where BatchNorm is frozen (eval mode: the `cpu` presets' frozen
//!   backbone, the paper preset after its first learning-rate drop) or absent.
//!   Dropout masks are each device's own draws.

use std::ops::Range;
use std::str::FromStr;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use burn_backend_collective::ops::FloatTensorOps;
use burn_collective::{AllReduceStrategy, CollectiveConfig, PeerId, ReduceOperation};

use crate::TrainError;

/// [`in_halves`] of a fallible `f`: an error of either half is the answer.
///
/// `f` over the two halves of `items` at once (split after a whole number of `align`-sized
/// batches, so that the batches are those of one pass over all), the outputs in order. A
/// network's forward pass on one image or batch leaves one of two cores mostly idle (XFeat's
/// sparse extraction on 640x360 frames: 61 ms an image one at a time, 50 ms two at a time on
/// 2 cores; BENCHMARKS.md); each answer is the same. With one thread, or one batch, `f` runs
/// once on all.
pub fn try_in_halves<T: Sync, R: Send, E: Send>(
    items: &[T],
    align: usize,
    f: impl Fn(&[T]) -> Result<Vec<R>, E> + Sync,
) -> Result<Vec<R>, E> {
    let align = align.max(1);
    if items.len() <= align || rayon::current_num_threads() < 2 {
        return f(items);
    }
    let mid = ((items.len() / align).div_ceil(2) * align).min(items.len());
    let (a, b) = items.split_at(mid);
    let (first, second) = rayon::join(|| f(a), || f(b));
    let mut out = first?;
    out.extend(second?);
    Ok(out)
}

/// `f` over the two halves of `items` at once (split after a whole number of `align`-sized
/// batches), the outputs in order: [`try_in_halves`] for an `f` that cannot fail.
pub fn in_halves<T: Sync, R: Send>(
    items: &[T],
    align: usize,
    f: impl Fn(&[T]) -> Vec<R> + Sync,
) -> Vec<R> {
    match try_in_halves(items, align, |part| {
        Ok::<_, std::convert::Infallible>(f(part))
    }) {
        Ok(out) => out,
        Err(never) => match never {},
    }
}

/// The flex backend of burn-collective's burn version, where gradients are reduced.
type Staging = burn_flex_collective::Flex;

/// This process's place in a run across several machines.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeSetup {
    /// Machines in the run (each runs `reloc train` with the same data, config and seed).
    pub nodes: u32,
    /// This machine's index, `0..nodes` (0 is the first shard of every batch).
    pub rank: u32,
    /// The global orchestrator (`reloc orchestrator --port P`), e.g. `ws://10.0.0.1:3456`.
    pub orchestrator: String,
    /// Where the other nodes reach this one (`ws://HOST:PORT`); this process listens on PORT.
    pub address: String,
}

/// The devices one training process uses, and its node in a multi-machine run.
#[derive(Clone, Debug)]
pub struct Placement {
    /// The plain (non-autodiff) devices of the replicas; the first runs validation and
    /// writes the checkpoints.
    pub devices: Vec<Device>,
    pub node: Option<NodeSetup>,
}

impl Placement {
    /// One device, one process: the ordinary training run.
    pub fn single(device: Device) -> Self {
        Self {
            devices: vec![device],
            node: None,
        }
    }

    /// Peers in the whole run (devices × nodes).
    pub fn peers(&self) -> usize {
        self.devices.len() * self.node.as_ref().map_or(1, |n| n.nodes as usize)
    }

    /// The global index of this process's first device.
    pub fn first_peer(&self) -> usize {
        self.devices.len() * self.node.as_ref().map_or(0, |n| n.rank as usize)
    }

    /// Whether gradients cross devices at all.
    pub fn is_parallel(&self) -> bool {
        self.peers() > 1
    }

    /// A placement that cannot run is an error naming what is wrong.
    pub fn check(&self, batch_size: usize) -> Result<(), TrainError> {
        let bad = |m: String| Err(TrainError::Invalid(m));
        if self.devices.is_empty() {
            return bad("no training device given".into());
        }
        if let Some(n) = &self.node {
            if n.nodes == 0 || n.rank >= n.nodes {
                return bad(format!(
                    "node rank {} is not below the number of nodes {}",
                    n.rank, n.nodes
                ));
            }
            address(&n.orchestrator, "orchestrator")?;
            data_port(&n.address)?;
        }
        if self.peers() > batch_size {
            return bad(format!(
                "{} peers ({} device(s) × {} node(s)) for a batch of {batch_size}: every peer needs a sample",
                self.peers(),
                self.devices.len(),
                self.node.as_ref().map_or(1, |n| n.nodes)
            ));
        }
        Ok(())
    }
}

fn address(s: &str, what: &str) -> Result<burn_communication_collective::Address, TrainError> {
    if !s.starts_with("ws://") && !s.starts_with("wss://") {
        return Err(TrainError::Invalid(format!(
            "{what} address `{s}`: expected ws://HOST:PORT"
        )));
    }
    burn_communication_collective::Address::from_str(s)
        .map_err(|e| TrainError::Invalid(format!("{what} address `{s}`: {e:?}")))
}

/// The port of a node address `ws://HOST:PORT`, where its data service listens.
fn data_port(node_address: &str) -> Result<u16, TrainError> {
    address(node_address, "node")?;
    node_address
        .rsplit(':')
        .next()
        .and_then(|p| p.trim_end_matches('/').parse::<u16>().ok())
        .ok_or_else(|| {
            TrainError::Invalid(format!(
                "node address `{node_address}`: no port (expected ws://HOST:PORT)"
            ))
        })
}

/// Shard `g` of a batch of `b` samples split over `p` peers: contiguous, sizes differing by at
/// most one (the first `b mod p` shards take one more).
pub fn shard_range(b: usize, p: usize, g: usize) -> Range<usize> {
    let (base, extra) = (b / p, b % p);
    let start = g * base + g.min(extra);
    start..start + base + usize::from(g < extra)
}

/// burn-collective's config for this process's peers.
fn collective_config(placement: &Placement) -> Result<CollectiveConfig, TrainError> {
    let mut cfg = CollectiveConfig::default()
        .with_num_devices(placement.devices.len())
        .with_local_all_reduce_strategy(AllReduceStrategy::Tree(2));
    if let Some(n) = &placement.node {
        cfg = cfg
            .with_num_nodes(n.nodes)
            .with_global_address(address(&n.orchestrator, "orchestrator")?)
            .with_node_address(address(&n.address, "node")?)
            .with_data_service_port(data_port(&n.address)?)
            .with_global_all_reduce_strategy(AllReduceStrategy::Ring);
    }
    Ok(cfg)
}

fn collective_error(what: &str, e: burn_collective::CollectiveError) -> TrainError {
    TrainError::Invalid(format!("burn-collective {what}: {e:?}"))
}

/// One registered peer of burn-collective (one per replica of this process).
#[derive(Debug)]
pub(crate) struct Peer {
    id: PeerId,
}

/// Register this process's peers (all at once: registration waits for every local peer and,
/// across machines, for every node at the orchestrator).
pub(crate) fn register(placement: &Placement) -> Result<Vec<Peer>, TrainError> {
    let cfg = collective_config(placement)?;
    burn_collective::reset_collective::<Staging>();
    let first = placement.first_peer();
    let ids: Vec<PeerId> = (0..placement.devices.len())
        .map(|d| PeerId::from(first + d))
        .collect();
    on_every_peer(&ids, "register", |id| {
        burn_collective::register::<Staging>(*id, Default::default(), cfg.clone())
            .map_err(|e| collective_error("register", e))
    })?;
    Ok(ids.into_iter().map(|id| Peer { id }).collect())
}

/// Unregister every peer (at the end of a run; across machines, each node leaves the
/// orchestrator).
pub(crate) fn finish(peers: Vec<Peer>) -> Result<(), TrainError> {
    on_every_peer(&peers, "finish", |p| {
        burn_collective::finish_collective::<Staging>(p.id)
            .map_err(|e| collective_error("finish", e))
    })?;
    Ok(())
}

/// `f` on every item at once, one thread each (a collective operation returns only when every
/// local peer has called it), and the results in order; a thread that panics is an error
/// naming `what`.
fn on_every_peer<I: Sync, T: Send>(
    items: &[I],
    what: &str,
    f: impl Fn(&I) -> Result<T, TrainError> + Sync,
) -> Result<Vec<T>, TrainError> {
    std::thread::scope(|s| {
        let handles: Vec<_> = items.iter().map(|i| s.spawn(|| f(i))).collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .map_err(|_| TrainError::Invalid(format!("burn-collective {what} panicked")))?
            })
            .collect()
    })
}

impl Peer {
    /// The sum of `values` over every peer of the run (burn-collective's all-reduce).
    pub(crate) fn all_reduce_sum(&self, values: Vec<f32>) -> Result<Vec<f32>, TrainError> {
        let n = values.len();
        let t = Staging::float_from_data(
            burn_backend_collective::TensorData::new(values, [n]),
            &Default::default(),
        );
        let r = burn_collective::all_reduce::<Staging>(self.id, t, ReduceOperation::Sum)
            .map_err(|e| collective_error("all-reduce", e))?;
        let data = futures::executor::block_on(Staging::float_into_data(r))
            .map_err(|e| TrainError::Invalid(format!("burn-collective all-reduce: {e:?}")))?;
        data.to_vec::<f32>()
            .map_err(|e| TrainError::Invalid(format!("burn-collective all-reduce: {e:?}")))
    }

    /// `grads` of `model` summed over every peer: flattened in the module's parameter order
    /// into one buffer, all-reduced once, registered back with their shapes.
    pub(crate) fn all_reduce_grads<M: Module>(
        &self,
        model: &M,
        mut grads: GradientsParams,
    ) -> Result<GradientsParams, TrainError> {
        let mut flat = Flatten {
            grads: &mut grads,
            values: Vec::new(),
            layout: Vec::new(),
            device: None,
        };
        model.visit(&mut flat);
        let (values, layout, device) = (flat.values, flat.layout, flat.device);
        let Some(device) = device else {
            return Ok(grads); // nothing trains
        };
        let summed = self.all_reduce_sum(values)?;
        let mut out = GradientsParams::new();
        let mut offset = 0;
        for (id, shape) in layout {
            let n: usize = shape.iter().product();
            let Some(slice) = summed.get(offset..offset + n) else {
                return Err(TrainError::Invalid(
                    "burn-collective all-reduce returned fewer values than sent".into(),
                ));
            };
            register_grad(&mut out, id, slice.to_vec(), shape, &device)?;
            offset += n;
        }
        Ok(out)
    }
}

/// Registers a flat gradient of the given shape (its rank decides the tensor type).
fn register_grad(
    out: &mut GradientsParams,
    id: ParamId,
    values: Vec<f32>,
    shape: Vec<usize>,
    device: &Device,
) -> Result<(), TrainError> {
    macro_rules! reg {
        ($d:literal) => {
            out.register::<$d>(
                id,
                Tensor::<$d>::from_data(TensorData::new(values, shape), device),
            )
        };
    }
    match shape.len() {
        1 => reg!(1),
        2 => reg!(2),
        3 => reg!(3),
        4 => reg!(4),
        5 => reg!(5),
        r => {
            return Err(TrainError::Invalid(format!(
                "a parameter of rank {r}: data-parallel training reduces ranks 1 to 5"
            )))
        }
    }
    Ok(())
}

/// Takes every gradient out of `grads` in the module's parameter order.
struct Flatten<'a> {
    grads: &'a mut GradientsParams,
    values: Vec<f32>,
    layout: Vec<(ParamId, Vec<usize>)>,
    device: Option<Device>,
}

impl ModuleVisitor for Flatten<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.device.get_or_insert_with(|| g.device());
            self.layout.push((param.id, g.dims().to_vec()));
            self.values.extend(crate::tensor::to_vec(g));
        }
    }
}

/// Starts burn-collective's global orchestrator on `port` (all interfaces) and serves until
/// the process is stopped (Ctrl-C or SIGTERM).
pub fn serve_orchestrator(port: u16) -> Result<(), TrainError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| {
            TrainError::Invalid(format!("cannot start the orchestrator's runtime: {e}"))
        })?;
    rt.block_on(burn_collective::start_global_orchestrator(port));
    Ok(())
}

/// Milliseconds of `iters` all-reduces of `floats` values between `peers` local peers (one
/// thread each, the time of the slowest), as one data-parallel step exchanges its gradients
/// (`examples/bench_all_reduce.rs`).
pub fn bench_all_reduce(floats: usize, peers: usize, iters: usize) -> Result<Vec<f64>, TrainError> {
    let placement = Placement {
        devices: vec![Device::flex(); peers.max(1)],
        node: None,
    };
    let registered = register(&placement)?;
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t0 = std::time::Instant::now();
        on_every_peer(&registered, "all-reduce", |p| {
            p.all_reduce_sum(vec![1.0; floats])
        })?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    finish(registered)?;
    Ok(times)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The halves keep whole batches and the order: 100 items in batches of 16 split after 48
    /// (3 batches | 3 batches and the 4 left), 20 after 16, 16 or fewer not at all; an error
    /// of either half is the answer.
    #[test]
    fn in_halves_keeps_batches_and_order() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        pool.install(|| {
            for (n, first) in [(100usize, 48usize), (20, 16), (16, 16), (5, 5)] {
                let items: Vec<usize> = (0..n).collect();
                let calls = std::sync::Mutex::new(Vec::new());
                let out = try_in_halves(&items, 16, |part| {
                    calls.lock().unwrap().push((part[0], part.len()));
                    Ok::<_, ()>(part.iter().map(|v| v * 2).collect())
                })
                .unwrap();
                assert_eq!(out, items.iter().map(|v| v * 2).collect::<Vec<_>>());
                let mut calls = calls.into_inner().unwrap();
                calls.sort_unstable();
                assert_eq!(calls[0], (0, first), "{n}");
                if first < n {
                    assert_eq!(calls[1], (first, n - first), "{n}");
                } else {
                    assert_eq!(calls.len(), 1);
                }
            }
            let err = try_in_halves(&[1, 2, 3, 4], 1, |part| {
                if part.contains(&4) {
                    Err("four")
                } else {
                    Ok(part.to_vec())
                }
            });
            assert_eq!(err, Err("four"));
        });
    }

    /// Hand-worked splits: 16 over 2 → 8 + 8; 10 over 3 → 4 + 3 + 3; 3 over 3 → 1 each.
    #[test]
    fn shards_cover_the_batch_once() {
        assert_eq!(shard_range(16, 2, 0), 0..8);
        assert_eq!(shard_range(16, 2, 1), 8..16);
        assert_eq!(
            (0..3).map(|g| shard_range(10, 3, g)).collect::<Vec<_>>(),
            vec![0..4, 4..7, 7..10]
        );
        assert_eq!(shard_range(3, 3, 2), 2..3);
        assert_eq!(shard_range(7, 1, 0), 0..7);
        for b in 1..40 {
            for p in 1..=b.min(9) {
                let mut next = 0;
                for g in 0..p {
                    let r = shard_range(b, p, g);
                    assert_eq!(r.start, next);
                    assert!(!r.is_empty());
                    next = r.end;
                }
                assert_eq!(next, b);
            }
        }
    }

    #[test]
    fn bad_placements_are_errors_naming_the_field() {
        let mut p = Placement::single(Device::flex());
        p.check(16).unwrap();
        p.devices = vec![Device::flex(); 3];
        assert!(p.check(2).unwrap_err().to_string().contains("3 peers"));
        p.node = Some(NodeSetup {
            nodes: 2,
            rank: 2,
            orchestrator: "ws://127.0.0.1:1".into(),
            address: "ws://127.0.0.1:2".into(),
        });
        assert!(p.check(16).unwrap_err().to_string().contains("rank 2"));
        let node = |o: &str, a: &str| NodeSetup {
            nodes: 2,
            rank: 1,
            orchestrator: o.into(),
            address: a.into(),
        };
        p.node = Some(node("127.0.0.1:1", "ws://127.0.0.1:2"));
        assert!(p
            .check(16)
            .unwrap_err()
            .to_string()
            .contains("orchestrator"));
        p.node = Some(node("ws://127.0.0.1:1", "ws://127.0.0.1"));
        assert!(p.check(16).unwrap_err().to_string().contains("no port"));
        p.node = Some(node("ws://127.0.0.1:1", "ws://127.0.0.1:3461"));
        p.check(16).unwrap();
        assert_eq!((p.peers(), p.first_peer()), (6, 3));
    }

    /// Two local peers: the all-reduce sums their buffers (hand-worked values).
    #[test]
    fn two_local_peers_sum_their_buffers() {
        let mut p = Placement::single(Device::flex());
        p.devices.push(Device::flex());
        let peers = register(&p).unwrap();
        let out: Vec<Vec<f32>> = std::thread::scope(|s| {
            let hs: Vec<_> = peers
                .iter()
                .enumerate()
                .map(|(i, peer)| {
                    s.spawn(move || {
                        peer.all_reduce_sum(vec![i as f32, 1.0, 2.5 * i as f32])
                            .unwrap()
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(out[0], vec![1.0, 2.0, 2.5]);
        assert_eq!(out[1], out[0]);
        finish(peers).unwrap();
    }
}

//! Time of one data-parallel step's gradient exchange: burn-collective's all-reduce of a flat
//! buffer the size of a model's gradients between local peers (threads), as `reloc train
//! --devices` does once per step, host staging included.
//!
//! `cargo run --release -p reloc-train --example bench_all_reduce -- [FLOATS] [PEERS] [ITERS]`
//! (defaults: 49,820,000 floats = the paper model's parameters, 2 peers, 5 iterations).

#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark may panic

fn main() {
    let arg = |i: usize, d: usize| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let (floats, peers, iters) = (arg(1, 49_820_000), arg(2, 2), arg(3, 5));
    let ms = reloc_train::parallel::bench_all_reduce(floats, peers, iters).unwrap();
    let mut sorted = ms.clone();
    sorted.sort_by(f64::total_cmp);
    println!(
        "{{\"what\": \"all-reduce\", \"floats\": {floats}, \"peers\": {peers}, \"median_ms\": {:.1}, \"runs_ms\": {ms:?}}}",
        sorted[sorted.len() / 2]
    );
}

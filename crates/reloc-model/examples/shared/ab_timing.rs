//! Timing shared by the benchmark examples (`#[path]`-included: not an example itself).

use std::time::Instant;

/// Medians in milliseconds of `iters` timed runs of `f` (no warm-up: the caller's), and in
/// A/B mode of `iters` more.
///
/// A/B mode, for a noisy machine: with `RELOC_AB_VAR=NAME`, the runs alternate between the
/// environment variable `NAME` unset (A, the first median) and set to 1 (B, the second), so
/// that both sides see the same moments of the machine. For switches the code reads at every
/// call, e.g. `BURN_FLEX_NO_DIRECT_CONV`. Without it the second median is `None`.
pub fn ab_medians_ms(iters: usize, mut f: impl FnMut()) -> (f64, Option<f64>) {
    let ab = std::env::var("RELOC_AB_VAR").ok();
    let mut ms: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for i in 0..iters.max(1) * if ab.is_some() { 2 } else { 1 } {
        let side = i % 2 * usize::from(ab.is_some());
        if let Some(var) = &ab {
            if side == 0 {
                std::env::remove_var(var);
            } else {
                std::env::set_var(var, "1");
            }
        }
        let t = Instant::now();
        f();
        ms[side].push(t.elapsed().as_secs_f64() * 1e3);
    }
    if let Some(var) = &ab {
        std::env::remove_var(var);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied()
    };
    let [a, b] = &mut ms;
    (median(a).unwrap_or(0.0), median(b))
}

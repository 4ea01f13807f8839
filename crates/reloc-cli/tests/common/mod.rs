//! Helpers shared by the CLI integration tests.

#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)] // test helpers may panic

use std::process::{Command, Output};

/// Run `reloc` with `args` and require success (stderr in the failure message).
pub fn reloc(args: &[&str]) -> Output {
    let out = reloc_any(args);
    assert!(
        out.status.success(),
        "reloc {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Run `reloc` with `args`, whatever its exit status.
pub fn reloc_any(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(args)
        .output()
        .unwrap()
}

/// `reloc depth` on `world` with the simulated sparse and dense depth into `out`, plus `extra`.
pub fn simulated_depth(world: &str, out: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "depth",
        "--dataset",
        world,
        "--sparse",
        "simulate",
        "--dense",
        "simulate",
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    reloc(&args)
}

/// Every file under `root` (recursively; none if it does not exist).
pub fn paths_under(root: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

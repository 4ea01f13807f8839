//! `reloc serve` as a program: it answers as `reloc localize` does (same poses to 1e-9); killed
//! with SIGKILL under load and started again it is back within its load time and nothing on
//! disk changed; SIGTERM stops it gracefully. Loopback only, every wait bounded.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime};

mod common;
use common::reloc;

const MAP_FLAGS: [&str; 5] = [
    "--retrieval",
    "histogram",
    "--refine",
    "pnp",
    "--refine-features",
];

/// Every file under `root` with its size and modification time.
fn snapshot(root: &Path) -> BTreeMap<String, (u64, SystemTime)> {
    common::paths_under(root)
        .into_iter()
        .map(|p| {
            let m = std::fs::metadata(&p).unwrap();
            (p.display().to_string(), (m.len(), m.modified().unwrap()))
        })
        .collect()
}

/// `reloc serve` on `world`, and the address it printed once listening (at most 120 s), and
/// the seconds that took.
fn serve(world: &Path, extra: &[&str]) -> (Child, String, f64) {
    let t0 = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(["serve", "--map", &format!("street={}", world.display())])
        .args(MAP_FLAGS)
        .args(["orb", "--listen", "127.0.0.1:0"])
        .args(extra)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut seen = Vec::new();
    while Instant::now() < deadline {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(line) => {
                if let Some(rest) = line.strip_prefix("listening on http://") {
                    let addr = rest.split_whitespace().next().unwrap().to_string();
                    // Keep draining stderr so that the server never blocks on a full pipe.
                    std::thread::spawn(move || while rx.recv().is_ok() {});
                    return (child, addr, t0.elapsed().as_secs_f64());
                }
                seen.push(line);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("reloc serve did not start: {}", seen.join("\n"));
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(60)))
        .build()
        .into()
}

fn localize(addr: &str, f: &reloc_data::Frame) -> (u16, serde_json::Value) {
    let c = f.camera;
    let url = format!(
        "http://{addr}/v1/maps/street/localize?fx={}&fy={}&cx={}&cy={}",
        c.fx, c.fy, c.cx, c.cy
    );
    let body = std::fs::read(&f.image_path).unwrap();
    let mut r = agent()
        .post(&url)
        .header("Content-Type", "image/png")
        .send(&body[..])
        .unwrap();
    let status = r.status().as_u16();
    let text = r.body_mut().read_to_string().unwrap();
    (status, serde_json::from_str(&text).unwrap())
}

fn health(addr: &str) -> bool {
    agent()
        .get(format!("http://{addr}/health"))
        .call()
        .is_ok_and(|r| r.status().as_u16() == 200)
}

#[test]
fn serve_answers_as_localize_survives_sigkill_and_stops_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("street");
    let ws = w.to_str().unwrap();
    reloc(&[
        "world", "generate", "--world", "street", "--size", "128x72", "--frames", "30,8", "--out",
        ws,
    ]);
    let loc = dir.path().join("loc");
    let mut args = vec!["localize", "--dataset", ws];
    args.extend(MAP_FLAGS);
    args.extend(["orb", "--out", loc.to_str().unwrap()]);
    reloc(&args);
    let predictions: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(loc.join("predictions.json")).unwrap())
            .unwrap();
    let want: BTreeMap<String, Vec<f64>> = predictions["predictions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let m = p["world_from_cam"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            (p["name"].as_str().unwrap().to_string(), m)
        })
        .collect();
    let scene = reloc_data::open(&w).unwrap();
    let test: Vec<reloc_data::Frame> = scene.split(reloc_data::Split::Test).cloned().collect();
    let before = snapshot(&w);

    let (mut server, addr, load_secs) = serve(&w, &[]);
    for f in &test {
        let (status, r) = localize(&addr, f);
        assert_eq!(status, 200, "{r}");
        let got: Vec<f64> = r["world_from_cam"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        let d = got
            .iter()
            .zip(&want[&f.name])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-9, "{}: {d}", f.name);
    }

    // SIGKILL while four clients send queries; then start again.
    std::thread::scope(|s| {
        for c in 0..4 {
            let addr = &addr;
            let test = &test;
            s.spawn(move || {
                for i in 0..20 {
                    // Errors once it is killed: expected.
                    let f = &test[(c + i) % test.len()];
                    let c = f.camera;
                    let _ = agent()
                        .post(format!(
                            "http://{addr}/v1/maps/street/localize?fx={}&fy={}&cx={}&cy={}",
                            c.fx, c.fy, c.cx, c.cy
                        ))
                        .header("Content-Type", "image/png")
                        .send(&std::fs::read(&f.image_path).unwrap()[..]);
                }
            });
        }
        std::thread::sleep(Duration::from_millis(300));
        server.kill().unwrap(); // SIGKILL
        server.wait().unwrap();
    });
    assert_eq!(snapshot(&w), before, "files of the map changed");
    let (mut server, addr, restart_secs) = serve(&w, &[]);
    assert!(health(&addr));
    eprintln!("load {load_secs:.2} s, restart after SIGKILL {restart_secs:.2} s (to listening)");
    assert!(
        restart_secs <= 2.0 * load_secs + 5.0,
        "restart {restart_secs:.1} s against a first load of {load_secs:.1} s"
    );
    let (status, _) = localize(&addr, &test[0]);
    assert_eq!(status, 200);

    // SIGTERM: a graceful stop, exit status 0.
    let term = Command::new("kill")
        .args(["-TERM", &server.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = server.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "no stop 40 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");
    assert!(!health(&addr));
    assert_eq!(snapshot(&w), before, "files of the map changed");
}

#[test]
fn serve_refuses_bad_maps_and_tokens_with_one_error() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("token");
    std::fs::write(&empty, "  \n").unwrap();
    let out = common::reloc_any(&[
        "serve",
        "--map",
        "x=/nonexistent/map",
        "--retrieval",
        "histogram",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/map"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // A map name that is not one (a space), and an empty token file: one error each.
    let out = common::reloc_any(&[
        "serve",
        "--map",
        "x y=/nonexistent",
        "--retrieval",
        "histogram",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("\"x y\"") && err.contains("NAME=DIR"), "{err}");
    let out = common::reloc_any(&[
        "serve",
        "--map",
        "/nonexistent",
        "--token-file",
        empty.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("token file") && err.contains("empty"), "{err}");
}

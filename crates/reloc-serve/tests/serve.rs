//! `reloc serve` on loopback: answers equal `reloc localize`'s (`localize::run`) to 1e-9; every
//! hostile input of issue 34 refused with its status, code and field while `/health` keeps
//! answering; slow-drip clients dropped; the token; a full queue is `503` with `Retry-After`
//! and nothing else fails; the graceful stop; the responses match `docs/serve.openapi.yaml`.
//! Every loop is bounded in count and time.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use reloc_pipeline::localize::{self, LocalizeOptions};
use reloc_pipeline::localizer::Localizer;
use reloc_pipeline::options::{Retrieval, WorldPreset};
use reloc_pipeline::refine::RefineRequest;
use reloc_pipeline::world::{self, WorldOptions};
use reloc_pipeline::Silent;
use reloc_serve::response::{ErrorReply, LocalizeReply};
use reloc_serve::{LoadedMap, ServeConfig, Server};
use serde_json::Value;

/// A small street world (once per test that calls it; ~1 s).
fn world(dir: &Path) -> PathBuf {
    let data = dir.join("street");
    world::generate(
        &WorldOptions {
            preset: WorldPreset::Street,
            seed: 0,
            size: Some((160, 90)),
            frames: Some((30, 8)),
            format: reloc_world::OutputFormat::Reloc,
            overwrite: false,
        },
        &data,
        &Silent,
    )
    .unwrap();
    data
}

fn options(data: &Path) -> LocalizeOptions {
    let scene = reloc_data::open(data).unwrap();
    let refine = RefineRequest {
        features: Some("orb".into()),
        ..Default::default()
    }
    .options(&scene, data)
    .unwrap();
    LocalizeOptions {
        retrieval: Retrieval::Histogram,
        refine: Some(refine),
        ..LocalizeOptions::default()
    }
}

fn start(data: &Path, config: ServeConfig) -> Server {
    let scene = reloc_data::open(data).unwrap();
    let localizer =
        Localizer::new(scene, options(data), &burn::tensor::Device::flex(), &Silent).unwrap();
    localizer.warm_up(&Silent).unwrap();
    let map = LoadedMap::new("street", data.to_path_buf(), localizer, 0.0).unwrap();
    Server::start(
        vec![map],
        ServeConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 0)),
            ..config
        },
        false,
    )
    .unwrap()
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(60)))
        .build()
        .into()
}

/// A request's status, headers of interest and body.
struct Reply {
    status: u16,
    retry_after: Option<String>,
    body: String,
}

impl Reply {
    fn json(&self) -> Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("{e}: {}", self.body))
    }
    /// The refusal's (status, code, field).
    fn refusal(&self) -> (u16, String, Option<String>) {
        let e: ErrorReply =
            serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("{e}: {}", self.body));
        assert_eq!(e.error.status, self.status, "{}", self.body);
        (self.status, e.error.code, e.error.field)
    }
}

fn send(
    method: &str,
    url: &str,
    content_type: Option<&str>,
    token: Option<&str>,
    body: &[u8],
) -> Reply {
    let a = agent();
    let mut r = match method {
        "GET" => {
            let mut req = a.get(url);
            if let Some(t) = token {
                req = req.header("Authorization", t);
            }
            req.call()
        }
        _ => {
            let mut req = a.post(url);
            if let Some(c) = content_type {
                req = req.header("Content-Type", c);
            }
            if let Some(t) = token {
                req = req.header("Authorization", t);
            }
            req.send(body)
        }
    }
    .unwrap();
    Reply {
        status: r.status().as_u16(),
        retry_after: r
            .headers()
            .get("retry-after")
            .map(|v| v.to_str().unwrap().to_string()),
        body: r.body_mut().read_to_string().unwrap(),
    }
}

fn base(server: &Server) -> String {
    format!("http://{}", server.addr())
}

fn health_ok(server: &Server) {
    let r = send("GET", &format!("{}/health", base(server)), None, None, b"");
    assert_eq!(r.status, 200, "{}", r.body);
    assert_eq!(r.json()["status"], "ok");
}

/// The URL of a query with `frame`'s intrinsics.
fn query_url(server: &Server, frame: &reloc_data::Frame) -> String {
    reloc_serve::load::query_url(
        &base(server),
        "street",
        &reloc_serve::load::LoadQuery {
            name: frame.name.clone(),
            body: Vec::new(),
            content_type: String::new(),
            camera: frame.camera,
        },
    )
}

fn pose_matrix(r: &LocalizeReply) -> nalgebra::Matrix4<f64> {
    let m = r.world_from_cam.unwrap();
    nalgebra::Matrix4::from_fn(|i, j| m[i][j])
}

fn multipart(boundary: &str, image: &[u8], intrinsics: &str) -> Vec<u8> {
    let mut b = Vec::new();
    write!(b, "--{boundary}\r\nContent-Disposition: form-data; name=\"image\"; filename=\"q.png\"\r\nContent-Type: image/png\r\n\r\n").unwrap();
    b.extend_from_slice(image);
    write!(b, "\r\n--{boundary}\r\nContent-Disposition: form-data; name=\"intrinsics\"\r\nContent-Type: application/json\r\n\r\n{intrinsics}\r\n--{boundary}--\r\n").unwrap();
    b
}

#[test]
fn answers_equal_localize_runs_by_url_multipart_and_colmap_line() {
    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path());
    let scene = reloc_data::open(&data).unwrap();
    let (cli, _) = localize::run(
        &scene,
        &options(&data),
        &dir.path().join("loc"),
        &burn::tensor::Device::flex(),
        &Silent,
    )
    .unwrap();
    let server = start(&data, ServeConfig::default());
    let test: Vec<&reloc_data::Frame> = scene.split(reloc_data::Split::Test).collect();
    assert_eq!(test.len(), cli.len());
    let mut refined = 0;
    for (f, want) in test.iter().zip(&cli) {
        let bytes = std::fs::read(&f.image_path).unwrap();
        let r = send(
            "POST",
            &query_url(&server, f),
            Some("image/png"),
            None,
            &bytes,
        );
        assert_eq!(r.status, 200, "{}", r.body);
        let got: LocalizeReply = serde_json::from_str(&r.body).unwrap();
        assert_eq!(got.name, f.name);
        assert_eq!(got.nn.as_deref(), Some(want.nn.as_str()));
        let d = (pose_matrix(&got) - want.pose.world_from_cam_matrix())
            .abs()
            .max();
        assert!(d < 1e-9, "{}: {d}", f.name);
        let status = if want.refine.as_ref().is_some_and(|x| x.refined) {
            "refined"
        } else {
            "retrieval"
        };
        assert_eq!(got.status, status, "{}", r.body);
        refined += usize::from(status == "refined");
        assert!(!got.neighbours.is_empty() && got.neighbours[0] == want.nn);
        if status == "refined" {
            assert!(got.timing_ms.refinement > 0.0, "{:?}", got.timing_ms);
            assert!(
                got.refinement.as_ref().is_some_and(|r| r.inliers >= 25),
                "{}",
                r.body
            );
        }
    }
    assert!(
        refined > 0,
        "no query refined: the comparison did not cover the refinement"
    );
    // The same query as multipart with a JSON part, and with a COLMAP camera line (its
    // principal point half a pixel from reloc's).
    let f = test[0];
    let bytes = std::fs::read(&f.image_path).unwrap();
    let c = f.camera;
    let json = format!(
        r#"{{"fx": {}, "fy": {}, "cx": {}, "cy": {}, "name": "mp"}}"#,
        c.fx, c.fy, c.cx, c.cy
    );
    let r = send(
        "POST",
        &format!("{}/v1/maps/street/localize", base(&server)),
        Some("multipart/form-data; boundary=XyZ"),
        None,
        &multipart("XyZ", &bytes, &json),
    );
    assert_eq!(r.status, 200, "{}", r.body);
    let got: LocalizeReply = serde_json::from_str(&r.body).unwrap();
    assert_eq!(got.name, "mp");
    assert!(
        (pose_matrix(&got) - cli[0].pose.world_from_cam_matrix())
            .abs()
            .max()
            < 1e-9
    );
    let line = format!(
        "PINHOLE {} {} {} {} {} {}",
        c.width,
        c.height,
        c.fx,
        c.fy,
        c.cx + 0.5,
        c.cy + 0.5
    );
    let url = format!(
        "{}/v1/maps/street/localize?{}",
        base(&server),
        serde_urlencoded::to_string([("camera", line.as_str())]).unwrap()
    );
    let r = send("POST", &url, Some("image/png"), None, &bytes);
    assert_eq!(r.status, 200, "{}", r.body);
    let got: LocalizeReply = serde_json::from_str(&r.body).unwrap();
    assert!(
        (pose_matrix(&got) - cli[0].pose.world_from_cam_matrix())
            .abs()
            .max()
            < 1e-9
    );
    // The maps list says what is loaded.
    let r = send(
        "GET",
        &format!("{}/v1/maps", base(&server)),
        None,
        None,
        b"",
    );
    let maps = r.json();
    assert_eq!(maps["maps"][0]["name"], "street");
    assert_eq!(
        maps["maps"][0]["images"].as_u64(),
        Some(scene.split(reloc_data::Split::Train).count() as u64)
    );
    assert_eq!(maps["maps"][0]["refine"], "ORB");
    server.stop();
}

/// CRC-32 (IEEE) of PNG chunks, bit by bit.
fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG of `w x h` pixels in its header (with a valid CRC) and one small, empty IDAT: a
/// decompression bomb's shape.
fn png_header(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        out.extend_from_slice(&body);
        out.extend_from_slice(&crc32(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

fn png_of(w: u32, h: u32) -> Vec<u8> {
    let img = image::RgbImage::from_pixel(w, h, image::Rgb([90, 100, 110]));
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out
}

/// A refusal's status, code and field.
type Expected = (u16, &'static str, Option<&'static str>);

#[test]
fn hostile_input_is_refused_naming_the_field_and_health_keeps_answering() {
    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path());
    let server = start(
        &data,
        ServeConfig {
            max_image_bytes: 200_000,
            ..Default::default()
        },
    );
    let scene = reloc_data::open(&data).unwrap();
    let f = scene.split(reloc_data::Split::Test).next().unwrap();
    let good = std::fs::read(&f.image_path).unwrap();
    let url = query_url(&server, f);
    let post = |url: &str, ct: &str, body: &[u8]| send("POST", url, Some(ct), None, body);
    let k = "fx=100&fy=100&cx=10&cy=10";
    let at = |q: &str| format!("{}/v1/maps/street/localize?{q}", base(&server));
    // The query as a JPEG answers; cut in half, it is refused.
    let jpeg = {
        let img = image::load_from_memory(&good).unwrap().to_rgb8();
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
            .encode_image(&img)
            .unwrap();
        out
    };
    let whole = post(&url, "image/jpeg", &jpeg);
    assert_eq!(whole.status, 200, "{}", whole.body);
    let cases: Vec<(&str, Reply, Expected)> = vec![
        (
            "truncated PNG",
            post(&url, "image/png", &good[..good.len() / 2]),
            (400, "bad_request", Some("image")),
        ),
        (
            "truncated JPEG",
            post(&url, "image/jpeg", &jpeg[..jpeg.len() / 2]),
            (400, "bad_request", Some("image")),
        ),
        (
            "1x1 image",
            post(&at(k), "image/png", &png_of(1, 1)),
            (400, "bad_request", Some("image")),
        ),
        (
            "30000x30000 header",
            post(&at(k), "image/png", &png_header(30_000, 30_000)),
            (413, "image_too_large", Some("image")),
        ),
        (
            "random bytes",
            post(
                &url,
                "image/jpeg",
                &(0..5000u32)
                    .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
                    .collect::<Vec<_>>(),
            ),
            (400, "bad_request", Some("image")),
        ),
        (
            "empty body",
            post(&url, "image/png", b""),
            (400, "bad_request", Some("image")),
        ),
        (
            "NaN in JSON",
            post(
                &at(""),
                "multipart/form-data; boundary=B",
                &multipart("B", &good, r#"{"fx": NaN, "fy": 1, "cx": 1, "cy": 1}"#),
            ),
            (400, "bad_request", Some("intrinsics")),
        ),
        (
            "negative focal length",
            post(&at("fx=-100&fy=100&cx=64&cy=36"), "image/png", &good),
            (400, "bad_request", Some("fx")),
        ),
        (
            "NaN in the URL",
            post(&at("fx=100&fy=NaN&cx=64&cy=36"), "image/png", &good),
            (400, "bad_request", Some("fy")),
        ),
        (
            "no intrinsics",
            post(&at(""), "image/png", &good),
            (400, "bad_request", Some("intrinsics")),
        ),
        (
            "path-like map name",
            post(
                &format!("{}/v1/maps/..%2Fx/localize?{k}", base(&server)),
                "image/png",
                &good,
            ),
            (400, "bad_request", Some("name")),
        ),
        (
            "unknown map",
            post(
                &format!("{}/v1/maps/kitchen/localize?{k}", base(&server)),
                "image/png",
                &good,
            ),
            (404, "unknown_map", Some("name")),
        ),
        (
            "body over the limit",
            post(&url, "image/png", &vec![0u8; 300_000]),
            (413, "body_too_large", Some("body")),
        ),
        (
            "JSON body",
            post(&url, "application/json", b"{}"),
            (415, "unsupported_media_type", Some("Content-Type")),
        ),
        (
            "GIF",
            post(&url, "image/gif", b"GIF89a\x01\x00\x01\x00\x00\x00\x00"),
            (400, "bad_request", Some("image")),
        ),
        (
            "a 16x400 sliver",
            post(&at(k), "image/png", &png_of(16, 400)),
            (400, "bad_request", Some("image")),
        ),
        (
            "a parameter twice",
            post(&at("fx=100&fx=100&fy=100&cx=64&cy=36"), "image/png", &good),
            (400, "bad_request", Some("query")),
        ),
        (
            "an unknown parameter",
            post(&at("fx=100&fy=100&cx=64&cy=36&k1=0.1"), "image/png", &good),
            (400, "bad_request", Some("query")),
        ),
        (
            "unknown route",
            send("GET", &format!("{}/v2/x", base(&server)), None, None, b""),
            (404, "not_found", None),
        ),
        (
            "GET on localize",
            send("GET", &url, None, None, b""),
            (405, "method_not_allowed", None),
        ),
    ];
    for (what, reply, (status, code, field)) in cases {
        let (s, c, fl) = reply.refusal();
        assert_eq!(
            (s, c.as_str(), fl.as_deref()),
            (status, code, field),
            "{what}: {}",
            reply.body
        );
        health_ok(&server);
    }
    // A good query still answers after all of them.
    let r = post(&url, "image/png", &good);
    assert_eq!(r.status, 200, "{}", r.body);
    server.stop();
}

/// Reads from `s` until the server closes it or `limit` passes; what arrived and whether it
/// closed.
fn read_until_closed(s: &mut TcpStream, limit: Duration) -> (String, bool) {
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let t0 = Instant::now();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while t0.elapsed() < limit {
        match s.read(&mut buf) {
            Ok(0) => return (String::from_utf8_lossy(&got).into(), true),
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return (String::from_utf8_lossy(&got).into(), true),
        }
    }
    (String::from_utf8_lossy(&got).into(), false)
}

#[test]
fn slow_drip_clients_are_dropped_while_health_answers() {
    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path());
    let server = start(
        &data,
        ServeConfig {
            header_timeout_secs: 1.0,
            body_timeout_secs: 1.0,
            ..Default::default()
        },
    );
    // Headers begun, never finished.
    let mut a = TcpStream::connect(server.addr()).unwrap();
    a.write_all(b"POST /v1/maps/street/localize HTTP/1.1\r\nHost: x\r\n")
        .unwrap();
    // Headers whole, the body promised and dripped.
    let mut b = TcpStream::connect(server.addr()).unwrap();
    b.write_all(b"POST /v1/maps/street/localize?fx=1&fy=1&cx=1&cy=1 HTTP/1.1\r\nHost: x\r\nContent-Type: image/png\r\nContent-Length: 1000\r\n\r\n\x89PN").unwrap();
    health_ok(&server);
    let t0 = Instant::now();
    let (_, closed) = read_until_closed(&mut a, Duration::from_secs(8));
    assert!(closed, "the half-sent headers kept the connection open");
    let (reply, _) = read_until_closed(&mut b, Duration::from_secs(8));
    assert!(reply.starts_with("HTTP/1.1 408"), "{reply}");
    assert!(reply.contains("\"field\":\"body\""), "{reply}");
    assert!(t0.elapsed() < Duration::from_secs(8));
    health_ok(&server);
    server.stop();
}

#[test]
fn a_token_is_required_when_configured() {
    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path());
    let server = start(
        &data,
        ServeConfig {
            token: Some("s3cret-token".into()),
            ..Default::default()
        },
    );
    let url = format!("{}/health", base(&server));
    for (auth, status, message) in [
        (None, 401, "missing"),
        (Some("Bearer wrong"), 401, "wrong token"),
        (Some("Basic s3cret-token"), 401, "Bearer"),
        (Some("Bearer s3cret-token"), 200, ""),
        (Some("bearer s3cret-token"), 200, ""),
    ] {
        let r = send("GET", &url, None, auth, b"");
        assert_eq!(r.status, status, "{auth:?}: {}", r.body);
        if status == 401 {
            let (_, code, field) = r.refusal();
            assert_eq!(
                (code.as_str(), field.as_deref()),
                ("unauthorized", Some("Authorization"))
            );
            assert!(r.body.contains(message), "{}", r.body);
        }
    }
    server.stop();
}

#[test]
fn a_full_queue_is_503_with_retry_after_and_nothing_else_fails() {
    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path());
    let server = start(
        &data,
        ServeConfig {
            workers: 1,
            max_queue: 0,
            ..Default::default()
        },
    );
    let scene = reloc_data::open(&data).unwrap();
    let f = scene.split(reloc_data::Split::Test).next().unwrap().clone();
    let body = std::fs::read(&f.image_path).unwrap();
    let url = query_url(&server, &f);
    // 8 clients at once, 4 queries each: one worker, no queue.
    let replies: Vec<Reply> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..8)
            .map(|_| {
                s.spawn(|| {
                    (0..4)
                        .map(|_| send("POST", &url, Some("image/png"), None, &body))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    let ok = replies.iter().filter(|r| r.status == 200).count();
    let busy: Vec<&Reply> = replies.iter().filter(|r| r.status == 503).collect();
    assert_eq!(ok + busy.len(), 32, "statuses other than 200 and 503");
    assert!(
        ok >= 1 && !busy.is_empty(),
        "{ok} answered, {} refused",
        busy.len()
    );
    for r in &busy {
        assert_eq!(r.retry_after.as_deref(), Some("1"));
        assert_eq!(r.refusal().1, "unavailable");
    }
    // The metrics count what happened.
    let m = send(
        "GET",
        &format!("{}/metrics", base(&server)),
        None,
        None,
        b"",
    )
    .body;
    let route = "route=\"/v1/maps/{name}/localize\"";
    let count = |s: u16| {
        reloc_serve::metrics::sample(
            &m,
            "reloc_requests_total",
            &format!("{route},status=\"{s}\""),
        )
        .unwrap_or(0.0)
    };
    assert_eq!(count(200) as usize, ok, "{m}");
    assert_eq!(count(503) as usize, busy.len(), "{m}");
    let n =
        reloc_serve::metrics::sample(&m, "reloc_request_duration_seconds_count", route).unwrap();
    assert_eq!(n as usize, 32);
    assert!(reloc_serve::metrics::sample(&m, "process_resident_memory_bytes", "").unwrap() > 1e6);
    assert_eq!(
        reloc_serve::metrics::sample(&m, "reloc_queue_depth", ""),
        Some(0.0)
    );
    server.stop();
}

#[test]
fn the_graceful_stop_finishes_queries_in_flight_and_refuses_new_ones() {
    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path());
    let server = start(
        &data,
        ServeConfig {
            workers: 1,
            max_queue: 8,
            ..Default::default()
        },
    );
    let scene = reloc_data::open(&data).unwrap();
    // Nine queries: one localised, eight queued (the queue holds 8).
    let frames: Vec<reloc_data::Frame> = scene
        .split(reloc_data::Split::Test)
        .take(9)
        .cloned()
        .collect();
    let addr = server.addr();
    let urls: Vec<(String, Vec<u8>)> = frames
        .iter()
        .map(|f| (query_url(&server, f), std::fs::read(&f.image_path).unwrap()))
        .collect();
    std::thread::scope(|s| {
        let in_flight: Vec<_> = urls
            .iter()
            .map(|(u, b)| s.spawn(move || send("POST", u, Some("image/png"), None, b)))
            .collect();
        // Wait until the queries are in (bounded), then stop.
        let t0 = Instant::now();
        let mut waiting = 0.0;
        while t0.elapsed() < Duration::from_secs(10) {
            let m = send("GET", &format!("http://{addr}/metrics"), None, None, b"").body;
            waiting = reloc_serve::metrics::sample(&m, "reloc_queue_depth", "").unwrap_or(0.0)
                + reloc_serve::metrics::sample(&m, "reloc_workers_busy", "").unwrap_or(0.0);
            if waiting >= 3.0 {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        // Otherwise the stop would not have found queries to finish.
        assert!(
            waiting >= 3.0,
            "only {waiting} queries in the server when it was stopped"
        );
        let stopper = s.spawn(move || server.stop());
        std::thread::sleep(Duration::from_millis(30));
        // A new request while draining: 503 (or, once stopped, no connection at all).
        let late = agent().get(format!("http://{addr}/health")).call();
        if let Ok(mut r) = late {
            assert_eq!(
                r.status().as_u16(),
                503,
                "{}",
                r.body_mut().read_to_string().unwrap()
            );
        }
        // Every query the server held when it was stopped finished (200); a query that came
        // later (a slow client thread) was refused (503), none was dropped.
        let replies: Vec<Reply> = in_flight.into_iter().map(|h| h.join().unwrap()).collect();
        let answered = replies.iter().filter(|r| r.status == 200).count();
        for r in &replies {
            assert!(matches!(r.status, 200 | 503), "{}: {}", r.status, r.body);
        }
        assert!(
            answered as f64 >= waiting,
            "{answered} answered, {waiting} were in the server at the stop"
        );
        stopper.join().unwrap();
    });
    assert!(
        TcpStream::connect(addr).is_err(),
        "still listening after the stop"
    );
}

// ---------------------------------------------------------------------------------------------
// The OpenAPI description

/// Checks `value` against an OpenAPI 3.1 schema (type, required, properties, items, enum,
/// `$ref` to components): the subset the description uses. The path is for the message.
fn check(spec: &Value, schema: &Value, value: &Value, path: &str) {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        let name = r.trim_start_matches("#/components/schemas/");
        let s = &spec["components"]["schemas"][name];
        assert!(!s.is_null(), "{path}: no schema {r}");
        return check(spec, s, value, path);
    }
    if let Some(types) = schema.get("type") {
        let types: Vec<&str> = match types {
            Value::String(t) => vec![t.as_str()],
            Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
            _ => panic!("{path}: type {types}"),
        };
        let ok = types.iter().any(|t| match *t {
            "null" => value.is_null(),
            "object" => value.is_object(),
            "array" => value.is_array(),
            "string" => value.is_string(),
            "number" => value.is_number(),
            "integer" => value.is_u64() || value.is_i64(),
            "boolean" => value.is_boolean(),
            other => panic!("{path}: unknown type {other}"),
        });
        assert!(ok, "{path}: {value} is not {types:?}");
    }
    if let Some(e) = schema.get("enum").and_then(Value::as_array) {
        assert!(e.contains(value), "{path}: {value} not in {e:?}");
    }
    if let (Some(obj), Some(props)) = (
        value.as_object(),
        schema.get("properties").and_then(Value::as_object),
    ) {
        for req in schema
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let k = req.as_str().unwrap();
            assert!(
                obj.contains_key(k),
                "{path}: required {k} missing in {value}"
            );
        }
        for (k, v) in obj {
            match props.get(k) {
                Some(s) => check(spec, s, v, &format!("{path}.{k}")),
                None => assert!(
                    schema.get("additionalProperties") != Some(&Value::Bool(false)),
                    "{path}: {k} is not in the description"
                ),
            }
        }
    }
    if let (Some(items), Some(a)) = (schema.get("items"), value.as_array()) {
        for (i, v) in a.iter().enumerate() {
            check(spec, items, v, &format!("{path}[{i}]"));
        }
    }
}

fn spec() -> Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/serve.openapi.yaml");
    let text = std::fs::read_to_string(&p).unwrap();
    serde_yaml_ng::from_str(&text).unwrap()
}

/// The schema the description gives for `status` of `method path` (JSON bodies).
fn response_schema<'a>(spec: &'a Value, method: &str, path: &str, status: u16) -> &'a Value {
    let op = &spec["paths"][path][method];
    assert!(!op.is_null(), "{method} {path} is not described");
    let mut r = &op["responses"][status.to_string()];
    assert!(
        !r.is_null(),
        "{method} {path}: status {status} is not described"
    );
    if let Some(to) = r.get("$ref").and_then(Value::as_str) {
        r = &spec["components"]["responses"][to.trim_start_matches("#/components/responses/")];
        assert!(!r.is_null(), "{method} {path} {status}: no response {to}");
    }
    let schema = &r["content"]["application/json"]["schema"];
    assert!(
        !schema.is_null(),
        "{method} {path} {status}: no JSON schema"
    );
    schema
}

#[test]
fn the_server_matches_its_openapi_description() {
    let spec = spec();
    // The routes described are the routes served.
    let mut described: Vec<(String, String)> = spec["paths"]
        .as_object()
        .unwrap()
        .iter()
        .flat_map(|(p, ops)| {
            ops.as_object()
                .unwrap()
                .keys()
                .map(move |m| (m.clone(), p.clone()))
        })
        .collect();
    described.sort();
    let mut served: Vec<(String, String)> = reloc_serve::ROUTES
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    served.sort();
    assert_eq!(described, served);

    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path());
    let server = start(
        &data,
        ServeConfig {
            max_image_bytes: 200_000,
            ..Default::default()
        },
    );
    let scene = reloc_data::open(&data).unwrap();
    let f = scene.split(reloc_data::Split::Test).next().unwrap();
    let good = std::fs::read(&f.image_path).unwrap();
    let url = query_url(&server, f);
    let b = base(&server);
    let localize = "/v1/maps/{name}/localize";
    let cases: Vec<(&str, &str, Reply)> = vec![
        (
            "get",
            "/health",
            send("GET", &format!("{b}/health"), None, None, b""),
        ),
        (
            "get",
            "/v1/maps",
            send("GET", &format!("{b}/v1/maps"), None, None, b""),
        ),
        (
            "post",
            localize,
            send("POST", &url, Some("image/png"), None, &good),
        ),
        (
            "post",
            localize,
            send("POST", &url, Some("image/png"), None, &good[..10]),
        ),
        (
            "post",
            localize,
            send(
                "POST",
                &format!("{b}/v1/maps/nope/localize"),
                Some("image/png"),
                None,
                &good,
            ),
        ),
        (
            "post",
            localize,
            send("POST", &url, Some("image/png"), None, &vec![1u8; 300_000]),
        ),
        (
            "post",
            localize,
            send("POST", &url, Some("text/plain"), None, b"x"),
        ),
    ];
    for (method, path, reply) in &cases {
        let schema = response_schema(&spec, method, path, reply.status);
        check(
            &spec,
            schema,
            &reply.json(),
            &format!("{method} {path} {}", reply.status),
        );
    }
    // Every route described is served (not the fallback's 404).
    for (method, path) in reloc_serve::ROUTES {
        let url = format!("{b}{}", path.replace("{name}", "street"));
        let r = send(&method.to_uppercase(), &url, Some("image/png"), None, b"");
        assert!(!r.body.contains("no route"), "{method} {path}: {}", r.body);
    }
    // /metrics is text, described as such.
    let m = send("GET", &format!("{b}/metrics"), None, None, b"");
    assert_eq!(m.status, 200);
    assert!(
        !spec["paths"]["/metrics"]["get"]["responses"]["200"]["content"]["text/plain"].is_null()
    );
    // Every status the handlers can answer is described for localize.
    for status in [200, 400, 401, 404, 405, 408, 413, 415, 500, 503] {
        response_schema(&spec, "post", localize, status);
    }
    server.stop();
}

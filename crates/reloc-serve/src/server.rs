//! The HTTP side: axum's router on hyper's HTTP/1 connections (with a header-read timeout
//! against slow-drip clients), the guard every request passes (token, draining, metrics, the
//! log line), the handlers, and the graceful stop.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::{MatchedPath, Path, Query, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use bytes::Bytes;
use http_body_util::BodyExt as _;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;
use tokio::sync::watch;

use crate::maps::{check_name, LoadedMap, MapInfo};
use crate::metrics::Metrics;
use crate::pool::{Failure, Pool, Refused};
use crate::request::{self, ImageLimits, Intrinsics, Refusal};
use crate::response::{ErrorReply, LocalizeReply, TimingMs};
use crate::{ServeConfig, ServeError};

/// The routes, as the OpenAPI description lists them (method, path pattern).
pub const ROUTES: [(&str, &str); 4] = [
    ("get", "/health"),
    ("get", "/metrics"),
    ("get", "/v1/maps"),
    ("post", "/v1/maps/{name}/localize"),
];

struct AppState {
    maps: BTreeMap<String, Arc<LoadedMap>>,
    pool: Pool,
    metrics: Metrics,
    config: ServeConfig,
    token_digest: Option<[u8; 32]>,
    draining: AtomicBool,
    /// Localisation requests between their headers and their answer.
    in_flight: AtomicUsize,
    started: Instant,
}

type Shared = Arc<AppState>;

/// A running server (its own threads: the network side on tokio, the localisation on the
/// worker pool).
pub struct Server {
    addr: SocketAddr,
    stop: watch::Sender<bool>,
    thread: Option<std::thread::JoinHandle<()>>,
    state: Shared,
}

impl Server {
    /// Binds `config.listen` and serves `maps`; with `on_signals`, SIGTERM or Ctrl-C starts the
    /// graceful stop.
    pub fn start(
        maps: Vec<LoadedMap>,
        config: ServeConfig,
        on_signals: bool,
    ) -> Result<Self, ServeError> {
        config.validate()?;
        if maps.is_empty() {
            return Err(ServeError::Config(
                "no map to serve (give --map DIR)".into(),
            ));
        }
        let mut by_name = BTreeMap::new();
        for m in maps {
            if by_name.contains_key(&m.name) {
                return Err(ServeError::Config(format!(
                    "two maps are named {:?}",
                    m.name
                )));
            }
            by_name.insert(m.name.clone(), Arc::new(m));
        }
        let listener = std::net::TcpListener::bind(config.listen)
            .map_err(|e| ServeError::Io(format!("listening on {}", config.listen), e))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| ServeError::Io("the listening socket".into(), e))?;
        let addr = listener
            .local_addr()
            .map_err(|e| ServeError::Io("the listening socket".into(), e))?;
        let pool = Pool::new(config.workers, config.max_queue, config.max_batch)
            .map_err(|e| ServeError::Io("starting the workers".into(), e))?;
        let state = Arc::new(AppState {
            maps: by_name,
            pool,
            metrics: Metrics::default(),
            token_digest: config.token.as_deref().map(digest),
            config,
            draining: AtomicBool::new(false),
            in_flight: AtomicUsize::new(0),
            started: Instant::now(),
        });
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            // Image decoding runs on tokio's blocking threads: a few, kept (each new thread
            // can bring glibc a new malloc arena, and resident memory creeps up with them).
            .max_blocking_threads(4)
            .thread_keep_alive(Duration::from_secs(600))
            .thread_name("reloc-http")
            .enable_all()
            .build()
            .map_err(|e| ServeError::Io("starting the HTTP runtime".into(), e))?;
        let (stop, stop_rx) = watch::channel(false);
        let app = router(Arc::clone(&state));
        let st = Arc::clone(&state);
        let stop_signal = stop.clone();
        let thread = std::thread::Builder::new()
            .name("reloc-serve".into())
            .spawn(move || {
                let looping = Arc::clone(&st);
                runtime.block_on(async move {
                    if on_signals {
                        tokio::spawn(stop_on_signals(stop_signal));
                    }
                    match tokio::net::TcpListener::from_std(listener) {
                        Ok(l) => accept_loop(l, app, looping, stop_rx).await,
                        Err(e) => tracing::error!(target: "reloc_serve", error = %e, "the listening socket"),
                    }
                });
                st.pool.close();
            })
            .map_err(|e| ServeError::Io("starting the server thread".into(), e))?;
        Ok(Self {
            addr,
            stop,
            thread: Some(thread),
            state,
        })
    }

    /// The address it listens on (the port chosen when `listen` asked for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// What `GET /v1/maps` lists.
    pub fn maps(&self) -> Vec<MapInfo> {
        self.state.maps.values().map(|m| m.info.clone()).collect()
    }

    /// Starts the graceful stop (queries in flight finish, new requests get `503`) and waits
    /// for it.
    pub fn stop(mut self) {
        let _ = self.stop.send(true);
        self.join();
    }

    /// Waits until the server stops (a signal, with `on_signals`).
    pub fn wait(mut self) {
        self.join();
    }

    fn join(&mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        self.join();
    }
}

fn digest(token: &str) -> [u8; 32] {
    Sha256::digest(token.trim().as_bytes()).into()
}

async fn stop_on_signals(stop: watch::Sender<bool>) {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = term.recv() => tracing::info!(target: "reloc_serve", signal = "SIGTERM", "stopping"),
                    _ = tokio::signal::ctrl_c() => tracing::info!(target: "reloc_serve", signal = "SIGINT", "stopping"),
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
    let _ = stop.send(true);
    // A second Ctrl-C does not wait for the drain.
    if tokio::signal::ctrl_c().await.is_ok() {
        tracing::warn!(target: "reloc_serve", "second interrupt: exiting without waiting");
        std::process::exit(130);
    }
}

/// Accepts connections until stopped; then drains: new requests are answered `503` while the
/// queries in flight finish (at most `drain_timeout_secs`), then the connections close.
async fn accept_loop(
    listener: tokio::net::TcpListener,
    app: Router,
    state: Shared,
    mut stop: watch::Receiver<bool>,
) {
    let (close_tx, close_rx) = watch::channel(false);
    let mut conns = tokio::task::JoinSet::new();
    let header_timeout = Duration::from_secs_f64(state.config.header_timeout_secs);
    let mut deadline: Option<tokio::time::Instant> = None;
    loop {
        if let Some(d) = deadline {
            let quiet = state.in_flight.load(Ordering::SeqCst) == 0 && state.pool.idle();
            if quiet || tokio::time::Instant::now() >= d {
                break;
            }
        }
        tokio::select! {
            accepted = listener.accept(), if conns.len() < state.config.max_connections => match accepted {
                Ok((stream, _)) => {
                    let _ = stream.set_nodelay(true);
                    let service = TowerToHyperService::new(app.clone());
                    let mut close = close_rx.clone();
                    conns.spawn(async move {
                        let mut builder = hyper::server::conn::http1::Builder::new();
                        builder.timer(TokioTimer::new()).header_read_timeout(header_timeout);
                        let conn = builder.serve_connection(TokioIo::new(stream), service);
                        tokio::pin!(conn);
                        tokio::select! {
                            _ = conn.as_mut() => {}
                            _ = close.changed() => {
                                conn.as_mut().graceful_shutdown();
                                let _ = conn.await;
                            }
                        }
                    });
                }
                Err(e) => {
                    // Out of file descriptors and the like: wait, do not spin.
                    tracing::warn!(target: "reloc_serve", error = %e, "accept");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
            changed = stop.changed(), if deadline.is_none() => {
                let _ = changed;
                state.draining.store(true, Ordering::SeqCst);
                deadline = Some(tokio::time::Instant::now() + Duration::from_secs_f64(state.config.drain_timeout_secs));
                tracing::info!(
                    target: "reloc_serve",
                    in_flight = state.in_flight.load(Ordering::SeqCst),
                    "draining: new requests get 503, queries in flight finish"
                );
            }
            _ = tokio::time::sleep(Duration::from_millis(20)), if deadline.is_some() => {}
            Some(_) = conns.join_next(), if !conns.is_empty() => {}
        }
    }
    drop(listener);
    let _ = close_tx.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(5), async {
        while conns.join_next().await.is_some() {}
    })
    .await;
    conns.abort_all();
    tracing::info!(target: "reloc_serve", "stopped");
}

fn router(state: Shared) -> Router {
    Router::new()
        .route("/health", get(health))
        .route("/metrics", get(metrics))
        .route("/v1/maps", get(list_maps))
        .route("/v1/maps/{name}/localize", post(localize))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::middleware::from_fn_with_state(
            Arc::clone(&state),
            guard,
        ))
        .with_state(state)
}

/// A refusal as a response.
fn refuse(r: &Refusal) -> Response {
    let status = StatusCode::from_u16(r.status).unwrap_or(StatusCode::BAD_REQUEST);
    (status, Json(ErrorReply::from(r))).into_response()
}

fn unavailable(state: &AppState, message: &str, close: bool) -> Response {
    let mut resp = refuse(&Refusal::new(503, "unavailable", None, message.to_string()));
    let h = resp.headers_mut();
    h.insert(
        header::RETRY_AFTER,
        HeaderValue::from(state.config.retry_after_secs),
    );
    if close {
        h.insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    resp
}

/// Every request: the token, the draining refusal, then the handler; its count, latency and
/// log line.
async fn guard(State(state): State<Shared>, req: Request, next: Next) -> Response {
    let t0 = Instant::now();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |m| m.as_str().to_string());
    let method = req.method().clone();
    let path = req.uri().path().to_string();
    let resp = if let Some(refusal) = check_token(&state, req.headers()) {
        let mut r = refuse(&refusal);
        r.headers_mut()
            .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        r
    } else if state.draining.load(Ordering::SeqCst) {
        unavailable(&state, "the server is stopping", true)
    } else {
        next.run(req).await
    };
    let secs = t0.elapsed().as_secs_f64();
    let status = resp.status().as_u16();
    state.metrics.request(&route, status, secs);
    tracing::info!(
        target: "reloc_serve",
        method = %method,
        path = %path,
        status,
        ms = format_args!("{:.1}", secs * 1e3),
        "request"
    );
    resp
}

/// `None` when the request may pass (no token configured, or the right one).
fn check_token(state: &AppState, headers: &HeaderMap) -> Option<Refusal> {
    let want = state.token_digest.as_ref()?;
    let refusal = |m: &str| {
        Some(Refusal::new(
            401,
            "unauthorized",
            Some("Authorization"),
            m.to_string(),
        ))
    };
    let Some(value) = headers.get(header::AUTHORIZATION) else {
        return refusal("missing: send `Authorization: Bearer <token>`");
    };
    let Some(given) = value.to_str().ok().and_then(|v| {
        let (scheme, token) = v.split_once(' ')?;
        scheme.eq_ignore_ascii_case("bearer").then_some(token)
    }) else {
        return refusal("expected `Bearer <token>`");
    };
    if bool::from(digest(given).ct_eq(want)) {
        None
    } else {
        refusal("wrong token")
    }
}

async fn health(State(state): State<Shared>) -> Response {
    let g = &state.pool.gauges;
    Json(serde_json::json!({
        "status": "ok",
        "maps": state.maps.keys().collect::<Vec<_>>(),
        "workers": state.pool.workers,
        "busy": g.busy.load(Ordering::SeqCst),
        "queued": g.queued.load(Ordering::SeqCst),
        "uptime_secs": state.started.elapsed().as_secs_f64(),
    }))
    .into_response()
}

async fn metrics(State(state): State<Shared>) -> Response {
    let text = state.metrics.render(
        &state.pool.gauges,
        state.pool.workers,
        state.maps.len(),
        state.started.elapsed().as_secs_f64(),
    );
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response()
}

async fn list_maps(State(state): State<Shared>) -> Response {
    let maps: Vec<&MapInfo> = state.maps.values().map(|m| &m.info).collect();
    Json(serde_json::json!({ "maps": maps })).into_response()
}

async fn not_found(req: Request) -> Response {
    refuse(&Refusal::new(
        404,
        "not_found",
        None,
        format!(
            "no route {} {}; see docs/serve.openapi.yaml",
            req.method(),
            req.uri().path()
        ),
    ))
}

async fn method_not_allowed(req: Request) -> Response {
    refuse(&Refusal::new(
        405,
        "method_not_allowed",
        None,
        format!("{} is not allowed on {}", req.method(), req.uri().path()),
    ))
}

/// Decrements the in-flight count when the request ends (answered or dropped).
struct InFlight<'a>(&'a AtomicUsize);

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// `POST /v1/maps/{name}/localize`.
async fn localize(
    State(state): State<Shared>,
    path: Result<Path<String>, axum::extract::rejection::PathRejection>,
    query: Result<Query<Vec<(String, String)>>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let t0 = Instant::now();
    let admitted = state.in_flight.fetch_add(1, Ordering::SeqCst);
    let _guard = InFlight(&state.in_flight);
    // Admission before any costly work: at most the workers, the queue and one query per
    // worker being read and decoded; beyond, 503 without decoding (the body read on, bounded,
    // so that the client reads the answer).
    let cfg = &state.config;
    if admitted >= 2 * cfg.workers + cfg.max_queue {
        let limit = cfg.max_image_bytes;
        let _ = tokio::time::timeout(Duration::from_secs(2), read_body(body, limit)).await;
        return unavailable(
            &state,
            "every worker is busy and the queue is full; retry later",
            false,
        );
    }
    let name = match path {
        Ok(Path(n)) => n,
        Err(e) => {
            return refuse(&Refusal::new(
                400,
                "bad_request",
                Some("name"),
                e.body_text(),
            ));
        }
    };
    let map = match find_map(&state, &name) {
        Ok(m) => m,
        Err(r) => return refuse(&r),
    };
    let params = match query.map_err(|e| e.body_text()) {
        Ok(Query(p)) => match request::unique_params(p) {
            Ok(p) => p,
            Err(r) => return refuse(&r),
        },
        Err(e) => return refuse(&Refusal::new(400, "bad_request", Some("query"), e)),
    };
    let (rgb, intrinsics) = match read_query(&state, &headers, params, body).await {
        Ok(q) => q,
        Err(r) => return refuse(&r),
    };
    let decode_ms = t0.elapsed().as_secs_f64() * 1e3;
    let query_name = intrinsics.name.clone().unwrap_or_else(|| "query".into());
    let query = reloc_pipeline::localizer::Query {
        name: query_name.clone(),
        rgb,
        camera: intrinsics.camera,
    };
    let rx = match state.pool.submit(Arc::clone(&map), query) {
        Ok(rx) => rx,
        Err(Refused::Full) => {
            return unavailable(
                &state,
                "every worker is busy and the queue is full; retry later",
                false,
            )
        }
        Err(Refused::Closed) => return unavailable(&state, "the server is stopping", true),
    };
    let Ok(done) = rx.await else {
        return refuse(&Refusal::new(
            500,
            "internal",
            None,
            "the worker did not answer".into(),
        ));
    };
    let timing = TimingMs {
        decode: decode_ms,
        queue: done.queue_secs * 1e3,
        total: t0.elapsed().as_secs_f64() * 1e3,
        ..Default::default()
    };
    let reply = match done.result {
        Ok(answer) => {
            LocalizeReply::answered(&map.name, &answer, map.localizer.has_model(), timing)
        }
        Err(Failure::Unlocalisable(reason)) => {
            LocalizeReply::failed(&map.name, &query_name, reason, timing)
        }
        Err(Failure::Internal(message)) => {
            state.metrics.answer(&map.name, "internal_error");
            return refuse(&Refusal::new(500, "internal", None, message));
        }
    };
    state.metrics.answer(&map.name, &reply.status);
    Json(reply).into_response()
}

fn find_map(state: &AppState, name: &str) -> Result<Arc<LoadedMap>, Refusal> {
    if let Err(why) = check_name(name) {
        return Err(Refusal::new(
            400,
            "bad_request",
            Some("name"),
            format!(
                "{:?} is not a map name: {why}",
                name.chars().take(70).collect::<String>()
            ),
        ));
    }
    state.maps.get(name).cloned().ok_or_else(|| {
        Refusal::new(
            404,
            "unknown_map",
            Some("name"),
            format!(
                "no map named {name:?}; this server holds {}",
                state.maps.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        )
    })
}

/// The body read (within the size and time limits), the image checked from its header, the
/// intrinsics read, and the pixels decoded (on a blocking thread).
async fn read_query(
    state: &AppState,
    headers: &HeaderMap,
    params: HashMap<String, String>,
    body: Body,
) -> Result<(image::RgbImage, Intrinsics), Refusal> {
    let limit = state.config.max_image_bytes;
    // Matched without case; the multipart boundary is read from the header as sent.
    let content_type_sent = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    let content_type = content_type_sent.to_ascii_lowercase();
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    let body_timeout = Duration::from_secs_f64(state.config.body_timeout_secs);
    let bytes = match tokio::time::timeout(body_timeout, read_body(body, limit)).await {
        Err(_) => {
            return Err(Refusal::new(
                408,
                "timeout",
                Some("body"),
                format!(
                    "the body did not arrive within {:.0} s",
                    body_timeout.as_secs_f64()
                ),
            ))
        }
        Ok(Err(e)) => {
            return Err(Refusal::new(
                400,
                "bad_request",
                Some("body"),
                format!("reading it: {e}"),
            ))
        }
        Ok(Ok(ReadBody::Over(n))) => {
            let n = declared.map_or(format!("at least {n}"), |d| d.to_string());
            return Err(Refusal::new(
                413,
                "body_too_large",
                Some("body"),
                format!("{n} bytes is over the limit of {limit} bytes"),
            ));
        }
        Ok(Ok(ReadBody::Whole(b))) => b,
    };
    let (image_bytes, json) = if content_type.starts_with("multipart/form-data") {
        multipart_parts(&content_type_sent, bytes).await?
    } else if content_type.is_empty()
        || content_type.starts_with("image/")
        || content_type.starts_with("application/octet-stream")
    {
        (bytes, None)
    } else {
        return Err(Refusal::new(
            415,
            "unsupported_media_type",
            Some("Content-Type"),
            format!("{content_type:?}: send the image as the body (image/jpeg or image/png) with the intrinsics in the URL, or multipart/form-data with `image` and `intrinsics` parts"),
        ));
    };
    let limits = ImageLimits {
        max_pixels: state.config.max_image_pixels,
        min_side: state.config.min_image_side,
    };
    // The header, the intrinsics and the pixels, off the network threads.
    tokio::task::spawn_blocking(move || {
        image_and_intrinsics(&image_bytes, json.as_deref(), &params, limits)
    })
    .await
    .map_err(|e| Refusal::new(500, "internal", None, format!("decoding: {e}")))?
}

/// The image checked from its header, the intrinsics read (from the URL or the JSON part) and
/// checked against its size, then the pixels decoded.
fn image_and_intrinsics(
    image_bytes: &[u8],
    json: Option<&[u8]>,
    params: &HashMap<String, String>,
    limits: ImageLimits,
) -> Result<(image::RgbImage, Intrinsics), Refusal> {
    let (format, w, h) = request::image_header(image_bytes, limits)?;
    let from_url = request::intrinsics_from_params(params, (w, h))?;
    let intrinsics = match (json, from_url) {
        (Some(_), Some(_)) => {
            return Err(Refusal::new(
                400,
                "bad_request",
                Some("intrinsics"),
                "given both in the URL and in the `intrinsics` part".into(),
            ))
        }
        (Some(j), None) => request::intrinsics_from_json(j, (w, h))?,
        (None, Some(i)) => i,
        (None, None) => {
            return Err(Refusal::new(
                400,
                "bad_request",
                Some("intrinsics"),
                "missing: give fx, fy, cx, cy (pixels) or camera (a COLMAP camera line) in the URL, or an `intrinsics` JSON part".into(),
            ))
        }
    };
    if let Some(n) = &intrinsics.name {
        if n.is_empty() || n.len() > 256 || n.chars().any(char::is_control) {
            return Err(Refusal::new(
                400,
                "bad_request",
                Some("name"),
                "1 to 256 printable characters".into(),
            ));
        }
    }
    let rgb = request::decode_image(image_bytes, format, limits)?;
    Ok((rgb, intrinsics))
}

/// The `image` and `intrinsics` parts of a multipart body (the intrinsics' JSON may also carry
/// the query's `name`).
async fn multipart_parts(
    content_type: &str,
    body: Bytes,
) -> Result<(Bytes, Option<Bytes>), Refusal> {
    let bad = |m: String| Refusal::new(400, "bad_request", Some("multipart"), m);
    let boundary = multer::parse_boundary(content_type).map_err(|e| bad(format!("{e}")))?;
    let stream = futures_util::stream::once(async move { Ok::<Bytes, std::io::Error>(body) });
    let mut mp = multer::Multipart::new(stream, boundary);
    let (mut image, mut intrinsics) = (None, None);
    while let Some(field) = mp.next_field().await.map_err(|e| bad(format!("{e}")))? {
        let name = field.name().unwrap_or("").to_string();
        let data = field
            .bytes()
            .await
            .map_err(|e| bad(format!("part {name:?}: {e}")))?;
        let slot = match name.as_str() {
            "image" => &mut image,
            "intrinsics" => &mut intrinsics,
            other => {
                return Err(bad(format!(
                    "unknown part {:?}; expected `image` and `intrinsics`",
                    other.chars().take(40).collect::<String>()
                )))
            }
        };
        if slot.replace(data).is_some() {
            return Err(bad(format!("the part {name:?} is given twice")));
        }
    }
    let image = image.ok_or_else(|| {
        Refusal::new(
            400,
            "bad_request",
            Some("image"),
            "missing: no `image` part".into(),
        )
    })?;
    Ok((image, intrinsics))
}

/// A request body read within the limit, or how much of it arrived before it went over.
enum ReadBody {
    Whole(Bytes),
    Over(usize),
}

/// Reads `body`, keeping at most `limit` bytes. A body over the limit is read on (and
/// discarded, up to 8 times the limit) so that the client, still sending, reads the `413`
/// instead of a reset connection.
async fn read_body(mut body: Body, limit: usize) -> Result<ReadBody, axum::Error> {
    let mut kept = bytes::BytesMut::new();
    let mut seen = 0usize;
    while let Some(frame) = body.frame().await {
        let Ok(data) = frame?.into_data() else {
            continue;
        };
        seen += data.len();
        if seen <= limit {
            kept.extend_from_slice(&data);
        } else if seen > limit.saturating_mul(8) {
            break;
        }
    }
    Ok(if seen > limit {
        ReadBody::Over(seen)
    } else {
        ReadBody::Whole(kept.freeze())
    })
}

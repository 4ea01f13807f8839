//! `reloc serve`: load each map once and answer localisation requests over HTTP
//! (`reloc_serve`; the API in `docs/serve.openapi.yaml`).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use reloc_serve::{LoadedMap, ServeConfig, Server};

use crate::localize::MapArgs;

#[derive(Args, Debug)]
pub struct ServeArgs {
    /// A map: a dataset folder (its training split is the map; named after the folder) or
    /// `NAME=DIR`. Repeat for several maps; each is loaded once, with the options below.
    #[arg(long = "map", required = true, value_name = "[NAME=]DIR")]
    pub maps: Vec<String>,
    #[command(flatten)]
    pub map: MapArgs,
    /// The address to listen on. The default is loopback only; `0.0.0.0:8080` listens on every
    /// interface (give `--token-file` then). Port 0 picks a free port (printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Queries localised at once.
    #[arg(long, default_value_t = ServeConfig::default().workers)]
    pub workers: usize,
    /// Queries waiting for a worker beyond those; one more is answered 503 with Retry-After.
    #[arg(long, default_value_t = ServeConfig::default().max_queue)]
    pub max_queue: usize,
    /// Queued queries of one map a worker localises in one batched call (the same answers,
    /// more queries per second under load; 1: one at a time).
    #[arg(long, default_value_t = ServeConfig::default().max_batch)]
    pub max_batch: usize,
    /// The largest request body (bytes): 413 beyond.
    #[arg(long, default_value_t = ServeConfig::default().max_image_bytes)]
    pub max_image_bytes: usize,
    /// The largest image (width x height), read from its header before decoding: 413 beyond.
    #[arg(long, default_value_t = ServeConfig::default().max_image_pixels)]
    pub max_image_pixels: u64,
    /// Connections served at once (more wait to be accepted).
    #[arg(long, default_value_t = ServeConfig::default().max_connections)]
    pub max_connections: usize,
    /// A file holding the bearer token every request must carry (`Authorization: Bearer
    /// TOKEN`).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Seconds a client may take to send its headers (a slow client is dropped).
    #[arg(long, default_value_t = ServeConfig::default().header_timeout_secs)]
    pub header_timeout_secs: f64,
    /// Seconds a client may take to send its body (408 after).
    #[arg(long, default_value_t = ServeConfig::default().body_timeout_secs)]
    pub body_timeout_secs: f64,
    /// Seconds the graceful stop (SIGTERM, Ctrl-C) waits for the queries in flight.
    #[arg(long, default_value_t = ServeConfig::default().drain_timeout_secs)]
    pub drain_timeout_secs: f64,
    /// Log one JSON object per line (default: `key=value` text) on stderr.
    #[arg(long)]
    pub log_json: bool,
}

/// `[NAME=]DIR` → (name, folder).
fn map_spec(spec: &str) -> (String, PathBuf) {
    match spec.split_once('=') {
        Some((name, dir)) if !name.contains('/') && !name.is_empty() => {
            (name.to_string(), PathBuf::from(dir))
        }
        _ => {
            let dir = PathBuf::from(spec);
            (reloc_serve::maps::default_name(&dir), dir)
        }
    }
}

/// The bearer token in `path` (trimmed; refused when empty).
fn read_token(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the token file {}", path.display()))?;
    let token = text.trim().to_string();
    if token.is_empty() {
        bail!("the token file {} is empty", path.display());
    }
    if token.chars().any(char::is_whitespace) {
        bail!(
            "the token file {} holds whitespace inside the token (one token, one line)",
            path.display()
        );
    }
    Ok(token)
}

fn logs(json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("RELOC_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,reloc_serve=info"));
    use std::io::IsTerminal as _;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}

/// Loads one map: the dataset, the localizer with the options of `args`, and its warm-up.
fn load(
    name: &str,
    dir: &Path,
    args: &MapArgs,
    device: &burn::tensor::Device,
) -> Result<LoadedMap> {
    let t0 = Instant::now();
    let opened = crate::dataset::open_for(dir, args.needs())?;
    let options = args.options(&opened.scene, dir, None, false, 30.0)?;
    let bars = crate::progress::Bars::default();
    let localizer = reloc_pipeline::localizer::Localizer::new(opened.scene, options, device, &bars)
        .with_context(|| format!("loading the map {name} ({})", dir.display()))?;
    localizer
        .warm_up(&bars)
        .with_context(|| format!("the refinement's map features of {name}"))?;
    Ok(LoadedMap::new(
        name,
        dir.to_path_buf(),
        localizer,
        t0.elapsed().as_secs_f64(),
    )?)
}

pub fn run(args: &ServeArgs) -> Result<()> {
    logs(args.log_json);
    let config = ServeConfig {
        listen: args.listen,
        workers: args.workers,
        max_queue: args.max_queue,
        max_connections: args.max_connections,
        max_batch: args.max_batch,
        max_image_bytes: args.max_image_bytes,
        max_image_pixels: args.max_image_pixels,
        token: args.token_file.as_deref().map(read_token).transpose()?,
        header_timeout_secs: args.header_timeout_secs,
        body_timeout_secs: args.body_timeout_secs,
        drain_timeout_secs: args.drain_timeout_secs,
        ..Default::default()
    };
    config.validate()?;
    let device = reloc_train::select_device(&args.map.device)?;
    let mut maps = Vec::new();
    for spec in &args.maps {
        let (name, dir) = map_spec(spec);
        reloc_serve::maps::check_name(&name).map_err(|why| {
            anyhow::anyhow!("--map {spec}: the name {name:?}: {why} (give NAME=DIR)")
        })?;
        let m = load(&name, &dir, &args.map, &device)?;
        eprintln!(
            "map {}: {} images from {}, retrieval {}, refinement {}, model {}; loaded in {:.1} s",
            m.name,
            m.info.images,
            dir.display(),
            m.info.retrieval,
            m.info.refine.as_deref().unwrap_or("none"),
            m.info
                .model
                .as_ref()
                .map_or_else(|| "none".to_string(), |p| p.display().to_string()),
            m.info.load_secs
        );
        maps.push(m);
    }
    let names: Vec<String> = maps.iter().map(|m| m.name.clone()).collect();
    let server = Server::start(maps, config.clone(), true)?;
    let addr = server.addr();
    match (&config.token, config.loopback_only()) {
        (Some(_), _) => eprintln!("every request needs `Authorization: Bearer <the token in {}>`", args.token_file.as_deref().map(Path::display).map(|d| d.to_string()).unwrap_or_default()),
        (None, true) => eprintln!("no token: loopback only (anyone on this machine can query; --token-file to require one)"),
        (None, false) => eprintln!("warning: listening on {addr} WITHOUT a token: anyone who can reach it can query (give --token-file)"),
    }
    eprintln!(
        "config: {}",
        serde_json::to_string(&config).unwrap_or_default()
    );
    eprintln!(
        "listening on http://{addr} (maps: {}); POST /v1/maps/{{name}}/localize, GET /v1/maps, /health, /metrics; SIGTERM or Ctrl-C stops gracefully",
        names.join(", ")
    );
    server.wait();
    eprintln!("stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_spec_is_a_folder_or_name_equals_folder() {
        assert_eq!(
            map_spec("street=/data/w"),
            ("street".into(), PathBuf::from("/data/w"))
        );
        assert_eq!(
            map_spec("/data/my world"),
            ("my-world".into(), PathBuf::from("/data/my world"))
        );
        // An `=` inside a path is not a name.
        assert_eq!(map_spec("/data/a=b/w").1, PathBuf::from("/data/a=b/w"));
    }
}

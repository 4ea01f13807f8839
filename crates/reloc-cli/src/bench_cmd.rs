//! `reloc bench pipeline`: the training data pipeline timed apart from the network, so that
//! it can be compared with the training step (issue 5: "the data pipeline must never be the
//! bottleneck"). Measures, on a dataset with fused depth:
//!
//! * loading: decoding and resizing the training images and their fused depth (images/s);
//! * sample making (`reloc_train::pairs::make_sample`): real pairs with the query's rotation
//!   augmentation, In-Distribution and Out-of-Distribution pairs synthesised on the fly
//!   (samples/s on one thread and in parallel over a batch, as training does);
//! * tensor conversion with colour jitter (`images_to_tensor`, pairs/s).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use rand::SeedableRng;
use rayon::prelude::*;
use reloc_synth::WarpBuffers;
use reloc_train::pairs::{draw_pairs, make_sample, pair_index, real_pairs, Sample};
use reloc_train::{SynthMode, TrainConfig};
use serde_json::json;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Time loading, pair synthesis and tensor conversion (no network).
    Pipeline(PipelineArgs),
    /// Time the localisation of one query at a time against a map held in memory (the
    /// library's `Localizer`, as the Python package and a server call it).
    Localize(LocalizeBenchArgs),
    /// Load a running `reloc serve` with concurrent clients sending a dataset's test images
    /// (status counts, latency percentiles, answers per second, the server's memory).
    Serve(ServeBenchArgs),
}

#[derive(Args, Debug)]
pub struct ServeBenchArgs {
    /// The server, `http://HOST:PORT`.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// The map to query.
    #[arg(long)]
    pub map: String,
    /// The dataset whose test images (their files, as they are) and intrinsics are sent.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Concurrent clients, each sending one query after another.
    #[arg(long, default_value_t = 16)]
    pub clients: usize,
    /// Seconds the load lasts.
    #[arg(long, default_value_t = 60.0)]
    pub secs: f64,
    /// Stop after this many requests in all.
    #[arg(long)]
    pub max_requests: Option<u64>,
    /// A request's time limit (seconds).
    #[arg(long, default_value_t = 30.0)]
    pub timeout_secs: f64,
    /// The bearer token's file, when the server asks for one.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Send the images resized to this size (`WxH`, e.g. `640x360`, as a phone would send
    /// them) and encoded as JPEG (quality 90), with the intrinsics scaled to match; default:
    /// the files as they are.
    #[arg(long, value_parser = reloc_pipeline::options::parse_size)]
    pub query_size: Option<(u32, u32)>,
    /// Write the report (JSON) here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the JSON report only.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct LocalizeBenchArgs {
    /// Dataset folder: its training split is the map, its test split the queries.
    #[arg(long)]
    pub dataset: PathBuf,
    /// `histogram`, `thumbnail` or `imagenet` retrieval.
    #[arg(long, default_value = "histogram")]
    pub retrieval: String,
    /// Working short side of map and queries.
    #[arg(long, default_value_t = 90)]
    pub short_side: u32,
    /// Refine with PnP on these features (`orb`, `sift`, `xfeat`, `xfeat-lighterglue`).
    #[arg(long)]
    pub refine_features: Option<String>,
    /// Queries timed (the first N of the test split; 0: all).
    #[arg(long, default_value_t = 0)]
    pub queries: usize,
    /// The queries resized to `WxH` and passed through JPEG (quality 90), their intrinsics
    /// scaled: the pixels `reloc bench serve --query-size` sends.
    #[arg(long, value_parser = reloc_pipeline::options::parse_size)]
    pub query_size: Option<(u32, u32)>,
    /// Time one `localize_many` call over all the queries (queries per second, the rate
    /// `reloc bench serve` is compared with) instead of one call per query.
    #[arg(long)]
    pub many: bool,
    /// Print the JSON line only.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct PipelineArgs {
    /// Dataset folder (any layout reloc reads).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Fused depth folder from `reloc depth` (fixes the working resolution).
    #[arg(long)]
    pub depth: PathBuf,
    /// Samples per mode.
    #[arg(long, default_value_t = 256)]
    pub samples: usize,
    /// `outdoor` or `indoor` synthesis values (default by scene size).
    #[arg(long = "scene", value_parser = crate::scene_preset_parser())]
    pub scene_preset: Option<reloc_synth::ScenePreset>,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the JSON line only.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: &BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Pipeline(a) => pipeline(a),
        BenchCommand::Localize(a) => localize(a),
        BenchCommand::Serve(a) => serve(a),
    }
}

/// `reloc bench localize`: the map loaded once, the query images decoded into memory first,
/// then one `Localizer::localize` call per query, timed one by one (after one warm-up pass
/// over the queries, which computes the refinement's map features). Prints the median and
/// mean milliseconds per query; `tools/bench_python_localize.py` times the same calls from
/// Python.
fn localize(a: &LocalizeBenchArgs) -> Result<()> {
    use reloc_pipeline::localizer::{Localizer, Query};
    let scene = crate::dataset::open(&a.dataset)?;
    let retrieval = match a.retrieval.as_str() {
        "histogram" => reloc_pipeline::options::Retrieval::Histogram,
        "thumbnail" => reloc_pipeline::options::Retrieval::Thumbnail,
        "imagenet" => reloc_pipeline::options::Retrieval::Imagenet,
        other => bail!("--retrieval {other}: histogram, thumbnail or imagenet"),
    };
    let refine = match &a.refine_features {
        Some(f) => Some(
            reloc_pipeline::refine::RefineRequest {
                features: Some(f.clone()),
                ..Default::default()
            }
            .options(&scene, &a.dataset)?,
        ),
        None => None,
    };
    let options = reloc_pipeline::localize::LocalizeOptions {
        retrieval,
        short_side: a.short_side,
        refine,
        ..Default::default()
    };
    let progress = crate::progress::Bars::default();
    let t0 = Instant::now();
    let localizer = Localizer::new(
        scene.clone(),
        options,
        &burn::tensor::Device::flex(),
        &progress,
    )?;
    let map_secs = t0.elapsed().as_secs_f64();
    let mut frames: Vec<&reloc_data::Frame> = scene.split(reloc_data::Split::Test).collect();
    if a.queries > 0 {
        frames.truncate(a.queries);
    }
    let queries: Vec<Query> = frames
        .par_iter()
        .map(|f| match a.query_size {
            Some((w, h)) => {
                let bytes = std::fs::read(&f.image_path)
                    .with_context(|| format!("reading {}", f.image_path.display()))?;
                let q = resized_query(f, &bytes, w, h)?;
                Ok(Query {
                    name: q.name,
                    rgb: image::load_from_memory(&q.body)?.to_rgb8(),
                    camera: q.camera,
                })
            }
            None => Ok(Query {
                name: f.name.clone(),
                rgb: reloc_data::load_rgb(&f.image_path)?,
                camera: f.camera,
            }),
        })
        .collect::<Result<_>>()?;
    localizer.warm_up(&progress)?;
    if a.many {
        let t = Instant::now();
        let (answers, _) = localizer.localize_many(&queries, None, &progress)?;
        let secs = t.elapsed().as_secs_f64();
        let line = json!({
            "queries": answers.len(),
            "map_load_secs": map_secs,
            "secs": secs,
            "queries_per_sec": answers.len() as f64 / secs,
            "retrieval": a.retrieval,
            "refine_features": a.refine_features,
            "query_size": a.query_size,
        });
        if !a.json {
            eprintln!(
                "localize_many: {} queries in {secs:.1} s: {:.2} queries/s (map loaded in {map_secs:.1} s)",
                answers.len(),
                answers.len() as f64 / secs
            );
        }
        println!("{line}");
        return Ok(());
    }
    for q in &queries {
        localizer.localize(q)?;
    }
    let mut ms: Vec<f64> = Vec::with_capacity(queries.len());
    for q in &queries {
        let t = Instant::now();
        localizer.localize(q)?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mean = ms.iter().sum::<f64>() / ms.len().max(1) as f64;
    let median = reloc_eval::median(&ms);
    let line = json!({
        "queries": ms.len(),
        "map_load_secs": map_secs,
        "median_ms_per_query": median,
        "mean_ms_per_query": mean,
        "retrieval": a.retrieval,
        "refine_features": a.refine_features,
    });
    if !a.json {
        eprintln!(
            "localize: {} queries one at a time: median {median:.2} ms, mean {mean:.2} ms per query (map loaded in {map_secs:.1} s)",
            ms.len()
        );
    }
    println!("{line}");
    Ok(())
}

fn pipeline(a: &PipelineArgs) -> Result<()> {
    if a.samples == 0 {
        bail!("--samples must be positive");
    }
    let t0 = Instant::now();
    let scene = crate::dataset::open(&a.dataset)?;
    let views = reloc_pipeline::synth::load_training_views(
        &scene,
        &a.depth,
        &crate::progress::Bars::default(),
    )?;
    let load_s = t0.elapsed().as_secs_f64();
    let n_views = views.len();
    let (w, h) = views
        .first()
        .map(|v| v.rgb.dimensions())
        .ok_or_else(|| anyhow::anyhow!("no training views"))?;
    let (engine, _) = reloc_pipeline::synth::engine_for(
        views,
        reloc_pipeline::options::ViewMode::Out,
        a.scene_preset,
    )?;
    let cfg = TrainConfig::cpu();
    let index = pair_index(&engine.views, &cfg.pair_retrieval);
    let pairs = real_pairs(&engine.views, &index, &cfg);
    if pairs.pairs.is_empty() {
        bail!("no real pairs in this dataset");
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let chosen = draw_pairs(&pairs.pairs, a.samples, &mut rng);
    let make = |mode: SynthMode, p: &((usize, usize), u64), bufs: &mut WarpBuffers| -> Sample {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(p.1);
        make_sample(
            &engine,
            p.0,
            mode,
            0,
            cfg.epochs,
            &mut r,
            bufs,
            cfg.fill_holes,
        )
    };
    let mut rows = Vec::new();
    for (name, mode) in [
        ("real", SynthMode::None),
        ("in", SynthMode::In),
        ("out", SynthMode::Out),
    ] {
        let mut bufs = WarpBuffers::default();
        let t = Instant::now();
        let one: Vec<Sample> = chosen.iter().map(|p| make(mode, p, &mut bufs)).collect();
        let one_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let par: Vec<Sample> = chosen
            .par_chunks(cfg.batch_size.max(1))
            .flat_map_iter(|batch| {
                batch
                    .par_iter()
                    .map_init(WarpBuffers::default, |b, p| make(mode, p, b))
                    .collect::<Vec<_>>()
            })
            .collect();
        let par_s = t.elapsed().as_secs_f64();
        let synthetic = one.iter().filter(|s| s.synthetic).count();
        let same = one
            .iter()
            .zip(&par)
            .all(|(x, y)| x.query == y.query && x.nn == y.nn && x.weight == y.weight);
        if !same {
            bail!("parallel samples differ from sequential ones ({name}): not deterministic");
        }
        rows.push(json!({
            "mode": name,
            "samples": a.samples,
            "synthetic": synthetic,
            "samples_per_s_1_thread": a.samples as f64 / one_s,
            "samples_per_s_parallel": a.samples as f64 / par_s,
        }));
    }
    // Tensor conversion with jitter, batch by batch, as the training loop does.
    let mut bufs = WarpBuffers::default();
    let samples: Vec<Sample> = chosen
        .iter()
        .map(|p| make(SynthMode::None, p, &mut bufs))
        .collect();
    let device = burn::tensor::Device::flex();
    let t = Instant::now();
    for batch in samples.chunks(cfg.batch_size.max(1)) {
        let q: Vec<&image::RgbImage> = batch.iter().map(|s| &s.query).collect();
        let n: Vec<&image::RgbImage> = batch.iter().map(|s| &s.nn).collect();
        let _q = reloc_train::tensor::images_to_tensor(
            &q,
            w,
            h,
            Some((cfg.colour_jitter, &mut rng)),
            &device,
        ); // [B, 3, H, W]
        let _n = reloc_train::tensor::images_to_tensor(
            &n,
            w,
            h,
            Some((cfg.colour_jitter, &mut rng)),
            &device,
        ); // [B, 3, H, W]
    }
    let tensor_s = t.elapsed().as_secs_f64();
    let out = json!({
        "dataset": a.dataset,
        "views": n_views,
        "size": [w, h],
        "load_images_per_s": n_views as f64 / load_s,
        "threads": rayon::current_num_threads(),
        "sampling": rows,
        "tensor_pairs_per_s": a.samples as f64 / tensor_s,
    });
    if a.json {
        println!("{out}");
    } else {
        eprintln!(
            "pipeline on {} ({} views, {w}x{h}, {} threads): loading {:.0} images/s; tensors {:.0} pairs/s",
            a.dataset.display(),
            n_views,
            rayon::current_num_threads(),
            n_views as f64 / load_s,
            a.samples as f64 / tensor_s
        );
        for r in &rows {
            eprintln!(
                "  {:>4}: {:.0} samples/s on one thread, {:.0} samples/s in parallel ({} of {} synthetic)",
                r["mode"].as_str().unwrap_or("?"),
                r["samples_per_s_1_thread"].as_f64().unwrap_or(f64::NAN),
                r["samples_per_s_parallel"].as_f64().unwrap_or(f64::NAN),
                r["synthetic"],
                r["samples"]
            );
        }
        println!("{out}");
    }
    Ok(())
}

/// `reloc bench serve`: [`reloc_serve::load::run`] with the dataset's test images.
fn serve(a: &ServeBenchArgs) -> Result<()> {
    use reloc_serve::load::{LoadOptions, LoadQuery};
    let scene = crate::dataset::open(&a.dataset)?;
    let queries: Vec<LoadQuery> = scene
        .split(reloc_data::Split::Test)
        .map(|f| {
            let body = std::fs::read(&f.image_path)
                .with_context(|| format!("reading {}", f.image_path.display()))?;
            if let Some((w, h)) = a.query_size {
                return resized_query(f, &body, w, h);
            }
            let content_type = match image::guess_format(&body) {
                Ok(image::ImageFormat::Png) => "image/png",
                _ => "image/jpeg",
            };
            Ok(LoadQuery {
                name: f.name.clone(),
                body,
                content_type: content_type.into(),
                camera: f.camera,
            })
        })
        .collect::<Result<_>>()?;
    if queries.is_empty() {
        bail!("{}: no test frames to send", a.dataset.display());
    }
    let token = match &a.token_file {
        Some(p) => Some(
            std::fs::read_to_string(p)
                .with_context(|| format!("reading {}", p.display()))?
                .trim()
                .to_string(),
        ),
        None => None,
    };
    let opts = LoadOptions {
        base_url: a.url.clone(),
        map: a.map.clone(),
        token,
        clients: a.clients,
        duration_secs: a.secs,
        max_requests: a.max_requests,
        timeout_secs: a.timeout_secs,
    };
    if !a.json {
        eprintln!(
            "bench serve: {} clients for {:.0} s against {} (map {}), {} query images",
            a.clients,
            a.secs,
            a.url,
            a.map,
            queries.len()
        );
    }
    let r = reloc_serve::load::run(&opts, &queries);
    let json = serde_json::to_string(&r)?;
    if let Some(out) = &a.out {
        reloc_pipeline::error::fs::write(out, json.as_bytes())?;
    }
    if a.json {
        println!("{json}");
        return Ok(());
    }
    println!(
        "{} requests in {:.1} s: statuses {:?}, {} without an answer; answers {:?}",
        r.requests, r.wall_secs, r.statuses, r.transport_errors, r.answers
    );
    println!(
        "answered: {:.2}/s; latency p50 {:.0} ms, p90 {:.0} ms, p99 {:.0} ms, max {:.0} ms",
        r.answers_per_sec,
        r.answered_ms.p50,
        r.answered_ms.p90,
        r.answered_ms.p99,
        r.answered_ms.max
    );
    if r.refused_ms.count > 0 {
        println!(
            "refused (503): {}; latency p50 {:.1} ms, p99 {:.1} ms",
            r.refused_ms.count, r.refused_ms.p50, r.refused_ms.p99
        );
    }
    if let (Some(f), Some(l), Some(m)) = (r.rss_mb_first, r.rss_mb_last, r.rss_mb_max) {
        println!("server memory: {f:.0} MB at the start, {l:.0} MB at the end, {m:.0} MB at most");
    }
    if let Some(e) = &r.first_error {
        println!("first error: {e}");
    }
    if r.errors() > 0 {
        bail!("{} requests failed (neither 200 nor 503)", r.errors());
    }
    Ok(())
}

/// The frame's image resized to `w x h` and encoded as JPEG (quality 90), with its intrinsics
/// scaled (pixel centres stay pixel centres: `c' = (c + 0.5) s - 0.5`).
fn resized_query(
    f: &reloc_data::Frame,
    bytes: &[u8],
    w: u32,
    h: u32,
) -> Result<reloc_serve::load::LoadQuery> {
    let img = image::load_from_memory(bytes)
        .with_context(|| format!("decoding {}", f.image_path.display()))?
        .to_rgb8();
    let (sx, sy) = (
        f64::from(w) / f64::from(img.width()),
        f64::from(h) / f64::from(img.height()),
    );
    let big = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
    let mut body = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut body, 90)
        .encode_image(&big)
        .context("encoding a query as JPEG")?;
    let mut camera = f.camera;
    camera.width = w;
    camera.height = h;
    camera.fx *= sx;
    camera.fy *= sy;
    camera.cx = (camera.cx + 0.5) * sx - 0.5;
    camera.cy = (camera.cy + 0.5) * sy - 0.5;
    camera
        .validate()
        .with_context(|| format!("the intrinsics of {} at {w}x{h}", f.name))?;
    Ok(reloc_serve::load::LoadQuery {
        name: f.name.clone(),
        body,
        content_type: "image/jpeg".into(),
        camera,
    })
}

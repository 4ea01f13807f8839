//! The I/O edge: render every planned frame and write a dataset folder.
//!
//! Always written: reloc's own layout (`dataset.json`, `train.txt`, `test.txt`, see
//! `reloc_data::reloc_layout`) with `depth_exact: true` and `up_world = [0, 0, 1]`, and
//! `world.json` (the generating [`WorldConfig`]). Where the colour and depth files lie depends on
//! the [`OutputFormat`]:
//!
//! * `Reloc`: `images/<name>.png`, `depth/<name>.png` (16-bit, metres = value × depth_scale_m).
//! * `Cambridge`: `seqK/frameNNNNN.png`, `depth/seqK/frameNNNNN.png`, plus `dataset_train.txt` /
//!   `dataset_test.txt` with the three header lines of the original files and rows
//!   `seqK/frameNNNNN.png X Y Z W P Q R` (camera centre; `cam_from_world` quaternion, w first),
//!   and the SfM model a real scene ships, `reconstruction.nvm` (NVM_V3, written with
//!   `reloc_data::nvm::write_nvm`, read by `reloc_data::nvm::read_nvm`): one camera per frame,
//!   train and test, in plan order, named as in the lists (`seqK/frameNNNNN.png`), with the
//!   world camera's focal length, the frame's pose and no radial distortion; and sparse points
//!   from the exact rendered depth of the **training** frames only (test frames are queries): the
//!   pixels of a regular grid ([`nvm_grid_step`] pixels apart, about [`NVM_GRID_POINTS_PER_FRAME`]
//!   per frame) whose depth the depth PNG can hold, lifted to world coordinates, each with one
//!   measurement (its frame, the pixel relative to the principal point = image centre, feature
//!   index = running number within the frame) and the rendered colour. So
//!   `reloc_depth::sparse::nvm_points_for_image` gives each training frame exact sparse depth
//!   at its grid pixels, as it gives a real Cambridge image its SfM points.
//! * `SevenScenes`: `seq-NN/frame-NNNNNN.{color.png,depth.png,pose.txt}` (depth uint16
//!   millimetres, 0 = invalid; pose = 4x4 `world_from_cam`), `TrainSplit.txt` / `TestSplit.txt`
//!   with lines `sequenceN` (CRLF), `camera-intrinsics.txt` (3x3 `K`). The depth scale is
//!   0.001 m in this format whatever the config.
//! * `Kapture`: kapture 1.1 (`reloc_data::kapture::write_sensors`): training frames in
//!   `mapping/sensors/`, test frames in `query/sensors/`, each with `records_data/seq-NN/
//!   frame-NNNNNN.{png,depth}` (the depth raw float32 metres), one pinhole camera and a depth
//!   sensor at the camera on one rig, the rig's trajectory; the reloc layout's PNG depth under
//!   `depth/` too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ImageBuffer, Luma, RgbImage};
use rayon::prelude::*;
use reloc_data::nvm::{NvmCamera, NvmMeasurement, NvmModel, NvmPoint};
use reloc_data::reloc_layout::{
    pose_row_major, write_atomic, write_manifest, FrameRecord, Manifest,
};
use reloc_data::DepthPng;
use reloc_data::{DataError, DepthMap, LoadReport, Split};
use reloc_geometry::{quaternion_to_wxyz, PinholeCamera, Pose, Vector3};
use serde::{Deserialize, Serialize};

use crate::plan::PlannedFrame;
use crate::render::render_with_light;
use crate::scene::Scene;
use crate::worlds::plan_frames;
use crate::{WorldConfig, WorldError};

/// Where the files go (the reloc manifest is written in every case).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputFormat {
    #[default]
    Reloc,
    Cambridge,
    #[serde(rename = "7scenes")]
    SevenScenes,
    /// kapture 1.1 (`reloc_data::kapture`): training frames in `mapping/sensors/`, test frames
    /// in `query/sensors/`, float32 depth beside the images.
    Kapture,
}

impl OutputFormat {
    /// Parse `reloc`, `cambridge` or `7scenes`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "reloc" => Some(Self::Reloc),
            "cambridge" => Some(Self::Cambridge),
            "7scenes" | "sevenscenes" | "7-scenes" => Some(Self::SevenScenes),
            "kapture" => Some(Self::Kapture),
            _ => None,
        }
    }
}

/// Options of the writer.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WriteOptions {
    pub format: OutputFormat,
    /// Write into a folder that already holds a `dataset.json` (files are overwritten, others
    /// left alone).
    pub overwrite: bool,
}

/// What [`generate`] did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerateSummary {
    pub out: PathBuf,
    pub format: OutputFormat,
    pub train_frames: usize,
    pub test_frames: usize,
    pub depth_scale_m: f64,
    /// Mean fraction of pixels with a valid (encodable) depth.
    pub mean_valid_depth_fraction: f64,
    pub seconds: f64,
    pub frames_per_second: f64,
}

struct Paths {
    name: String,
    image: String,
    depth: String,
    pose_txt: Option<String>,
    /// kapture: the float32 depth map beside the image.
    raw_depth: Option<String>,
}

fn paths(format: OutputFormat, f: &PlannedFrame) -> Paths {
    match format {
        OutputFormat::Reloc => Paths {
            name: f.name.clone(),
            image: format!("images/{}.png", f.name),
            depth: format!("depth/{}.png", f.name),
            pose_txt: None,
            raw_depth: None,
        },
        OutputFormat::Cambridge => {
            let name = format!("seq{}/frame{:05}", f.sequence_index + 1, f.frame_index + 1);
            Paths {
                image: format!("{name}.png"),
                depth: format!("depth/{name}.png"),
                name,
                pose_txt: None,
                raw_depth: None,
            }
        }
        OutputFormat::SevenScenes => {
            let name = format!("seq-{:02}/frame-{:06}", f.sequence_index + 1, f.frame_index);
            Paths {
                image: format!("{name}.color.png"),
                depth: format!("{name}.depth.png"),
                pose_txt: Some(format!("{name}.pose.txt")),
                name,
                raw_depth: None,
            }
        }
        OutputFormat::Kapture => {
            let name = format!("seq-{:02}/frame-{:06}", f.sequence_index + 1, f.frame_index);
            let data = format!("{}/records_data", kapture_sensors(f.split));
            Paths {
                image: format!("{data}/{name}.png"),
                depth: format!("depth/{name}.png"),
                pose_txt: None,
                raw_depth: Some(format!("{data}/{name}.depth")),
                name: format!("{name}.png"),
            }
        }
    }
}

/// The kapture `sensors/` folder of a split: `mapping/sensors` (train), `query/sensors` (test).
fn kapture_sensors(split: Split) -> &'static str {
    match split {
        Split::Train => "mapping/sensors",
        Split::Test => "query/sensors",
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WorldError + '_ {
    move |e| WorldError::Data(DataError::io(path, e))
}

/// Writes `bytes` to `path` with reloc's atomic writer (a kill or a full disk leaves no
/// truncated file under the final name).
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), WorldError> {
    reloc_data::reloc_layout::write_atomic(path, bytes).map_err(WorldError::Data)
}

/// `img` as a PNG (fast compression), encoded in memory and written with [`write_file`].
fn write_png<P, C>(path: &Path, img: &ImageBuffer<P, C>) -> Result<(), WorldError>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut bytes = Vec::new();
    let encoder =
        PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Paeth);
    img.write_with_encoder(encoder)
        .map_err(|e| WorldError::Encode {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    write_file(path, &bytes)
}

fn write_rgb(path: &Path, img: &RgbImage) -> Result<(), WorldError> {
    write_png(path, img)
}

fn write_depth(path: &Path, img: &ImageBuffer<Luma<u16>, Vec<u16>>) -> Result<(), WorldError> {
    write_png(path, img)
}

/// The 7-Scenes `pose.txt` text of a frame: 4x4 `world_from_cam`, rows on lines.
pub fn seven_scenes_pose_text(pose: &reloc_geometry::Pose) -> String {
    let m = pose_row_major(pose);
    let mut s = String::new();
    for r in 0..4 {
        let row: Vec<String> = (0..4).map(|c| format!("{:.12e}", m[r * 4 + c])).collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

/// One Cambridge list row: `name X Y Z W P Q R` (centre, `cam_from_world` quaternion w first).
pub fn cambridge_row(image: &str, pose: &reloc_geometry::Pose) -> String {
    let c = pose.centre_world;
    let q = quaternion_to_wxyz(&pose.world_from_cam.inverse());
    format!(
        "{image} {:.9} {:.9} {:.9} {:.12} {:.12} {:.12} {:.12}\n",
        c.x, c.y, c.z, q[0], q[1], q[2], q[3]
    )
}

/// About how many grid pixels each training frame contributes to `reconstruction.nvm`
/// (see [`nvm_grid_step`]): enough for sparse depth and scale alignment, few enough that the
/// default street (1600 training frames) writes about 100 000 points.
pub const NVM_GRID_POINTS_PER_FRAME: u32 = 64;

/// The finest grid spacing of the `reconstruction.nvm` points, pixels.
pub const NVM_MIN_GRID_STEP_PX: u32 = 8;

/// Spacing in pixels of the regular grid whose pixels become `reconstruction.nvm` points:
/// `sqrt(width * height / NVM_GRID_POINTS_PER_FRAME)` rounded, at least
/// [`NVM_MIN_GRID_STEP_PX`] (30 px at 320x180: 11 x 6 pixels; 8 px at 64x36: 8 x 4). The grid
/// pixels are `(step / 2 + i step, step / 2 + j step)`.
pub fn nvm_grid_step(width: u32, height: u32) -> u32 {
    let area = width as f64 * height as f64;
    let step = (area / NVM_GRID_POINTS_PER_FRAME as f64).sqrt().round();
    (step as u32).max(NVM_MIN_GRID_STEP_PX)
}

/// One `reconstruction.nvm` point seen by one frame: world position, colour, integer pixel.
#[derive(Clone, Debug, PartialEq)]
struct FramePoint {
    xyz: Vector3<f64>,
    rgb: [u8; 3],
    pixel: (u32, u32),
}

/// The grid pixels of a frame whose depth is encodable in the depth PNG (`d16 > 0`: not sky,
/// not beyond 65534 × the depth scale), lifted to world coordinates with the rendered depth.
fn frame_points(
    camera: &PinholeCamera,
    pose: &Pose,
    img: &RgbImage,
    depth: &DepthMap,
    d16: &ImageBuffer<Luma<u16>, Vec<u16>>,
) -> Vec<FramePoint> {
    let step = nvm_grid_step(camera.width, camera.height);
    let mut out = Vec::new();
    for v in (step / 2..camera.height).step_by(step as usize) {
        for u in (step / 2..camera.width).step_by(step as usize) {
            let i = v as usize * camera.width as usize + u as usize;
            let d = depth.depth_m.get(i).copied().unwrap_or(0.0) as f64;
            let encodable = d16.as_raw().get(i).is_some_and(|q| *q > 0);
            if !(encodable && d.is_finite() && d > 0.0) {
                continue;
            }
            let xyz = pose.world_from_cam_point(&camera.unproject(u as f64, v as f64, d));
            out.push(FramePoint {
                xyz,
                rgb: img.get_pixel_checked(u, v).map_or([0; 3], |c| c.0),
                pixel: (u, v),
            });
        }
    }
    out
}

/// The `reconstruction.nvm` model: one camera per frame (`names[k]` for `frames[k]`), the points
/// of each frame in `points[k]` with one measurement each (pixel relative to the principal
/// point, which is the image centre; feature index = running number within the frame).
fn nvm_model(
    camera: &PinholeCamera,
    frames: &[PlannedFrame],
    names: &[&str],
    points: &[Vec<FramePoint>],
) -> NvmModel {
    let cameras = frames
        .iter()
        .zip(names)
        .map(|(f, name)| NvmCamera {
            name: name.to_string(),
            focal_px: camera.fx,
            pose: f.pose,
            radial_distortion: 0.0,
            input_quaternion_norm: 1.0,
            line: 0,
        })
        .collect();
    let mut nvm_points = Vec::with_capacity(points.iter().map(Vec::len).sum());
    for (image_index, frame_points) in points.iter().enumerate() {
        for (feature_index, p) in (0u32..).zip(frame_points) {
            nvm_points.push(NvmPoint {
                xyz: p.xyz,
                rgb: p.rgb,
                measurements: vec![NvmMeasurement {
                    image_index,
                    feature_index,
                    x: p.pixel.0 as f64 - camera.cx,
                    y: p.pixel.1 as f64 - camera.cy,
                }],
            });
        }
    }
    NvmModel {
        cameras,
        points: nvm_points,
        fixed_calibration: None,
        report: LoadReport::default(),
    }
}

/// The header of the Cambridge Landmarks `dataset_*.txt` files.
pub const CAMBRIDGE_HEADER: &str =
    "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z], Camera Orientation [W P Q R]\n\n";

/// Render the world described by `config` and write it as a dataset under `out`.
/// `progress(done, total)` is called (from worker threads) as frames finish.
pub fn generate(
    config: &WorldConfig,
    out: &Path,
    opts: &WriteOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<GenerateSummary, WorldError> {
    config.validate()?;
    let start = Instant::now();
    let manifest_path = out.join(reloc_data::reloc_layout::MANIFEST);
    if manifest_path.exists() && !opts.overwrite {
        return Err(WorldError::OutputExists {
            path: out.to_path_buf(),
        });
    }
    let depth_scale_m = if opts.format == OutputFormat::SevenScenes {
        0.001
    } else {
        config.depth_scale_m
    };
    let scene = Scene::build(config);
    let camera = config.camera();
    let frames = plan_frames(config);
    let all_paths: Vec<Paths> = frames.iter().map(|f| paths(opts.format, f)).collect();
    // Folders first (sequential, deterministic).
    let mut dirs: Vec<PathBuf> = Vec::new();
    for p in &all_paths {
        for rel in [&p.image, &p.depth] {
            if let Some(parent) = out.join(rel).parent() {
                if !dirs.iter().any(|d| d == parent) {
                    dirs.push(parent.to_path_buf());
                }
            }
        }
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    for d in &dirs {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    let total = frames.len();
    let done = AtomicUsize::new(0);
    let with_nvm = matches!(opts.format, OutputFormat::Cambridge | OutputFormat::Kapture);
    let rendered: Vec<(f64, Vec<FramePoint>)> = frames
        .par_iter()
        .zip(all_paths.par_iter())
        .map(|(f, p)| -> Result<(f64, Vec<FramePoint>), WorldError> {
            let (img, depth) = render_with_light(&scene, &camera, &f.pose, &f.light);
            write_rgb(&out.join(&p.image), &img)?;
            let d16 = depth.to_u16(depth_scale_m);
            let valid = d16.as_raw().iter().filter(|v| **v > 0).count() as f64
                / d16.as_raw().len().max(1) as f64;
            // SfM-like points for `reconstruction.nvm`, from training frames only.
            let points = if with_nvm && f.split == Split::Train {
                frame_points(&camera, &f.pose, &img, &depth, &d16)
            } else {
                Vec::new()
            };
            write_depth(&out.join(&p.depth), &d16)?;
            if let Some(raw) = &p.raw_depth {
                write_file(
                    &out.join(raw),
                    &reloc_data::kapture::encode_raw_depth(&depth),
                )?;
            }
            if let Some(pose_txt) = &p.pose_txt {
                let path = out.join(pose_txt);
                write_file(&path, seven_scenes_pose_text(&f.pose).as_bytes())?;
            }
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            progress(n, total);
            Ok((valid, points))
        })
        .collect::<Result<_, _>>()?;
    let (valid, points): (Vec<f64>, Vec<Vec<FramePoint>>) = rendered.into_iter().unzip();

    // Manifest.
    let mut manifest = Manifest::new(config.name.clone(), depth_scale_m);
    manifest.depth_exact = true;
    manifest.up_world = Some([0.0, 0.0, 1.0]);
    manifest.cameras.push(camera);
    for (f, p) in frames.iter().zip(&all_paths) {
        manifest.frames.push(FrameRecord {
            name: p.name.clone(),
            image: p.image.clone(),
            depth: Some(p.depth.clone()),
            camera: 0,
            split: f.split,
            sequence: Some(p.name.split('/').next().unwrap_or("").to_string()),
            world_from_cam: pose_row_major(&f.pose),
            depth_invalid: None,
            depth_registration: None,
        });
    }
    write_manifest(out, &manifest)?;
    let json = serde_json::to_string_pretty(config)
        .map_err(|e| WorldError::InvalidConfig(e.to_string()))?;
    write_atomic(&out.join("world.json"), json.as_bytes())?;

    match opts.format {
        OutputFormat::Reloc => {}
        OutputFormat::Kapture => {
            for split in [Split::Train, Split::Test] {
                let prefix = format!("{}/records_data/", kapture_sensors(split));
                let records: Vec<reloc_data::kapture::RecordOut> = frames
                    .iter()
                    .zip(&all_paths)
                    .enumerate()
                    .filter(|(_, (f, _))| f.split == split)
                    .map(|(k, (f, p))| reloc_data::kapture::RecordOut {
                        timestamp: k as u64,
                        pose: f.pose,
                        image: p.image.trim_start_matches(&prefix).to_string(),
                        depth: p
                            .raw_depth
                            .as_ref()
                            .map(|d| d.trim_start_matches(&prefix).to_string()),
                    })
                    .collect();
                reloc_data::kapture::write_sensors(
                    &out.join(kapture_sensors(split)),
                    &camera,
                    &records,
                )?;
            }
            // The training frames' grid points (as in `reconstruction.nvm`) as the mapping's
            // reconstruction: `points3d.txt` and which image observes each.
            let prefix = format!("{}/records_data/", kapture_sensors(Split::Train));
            let mut pts = String::from("# kapture format: 1.1\n# X, Y, Z, R, G, B\n");
            let mut obs = String::from(
                "# kapture format: 1.1\n# point3d_id, keypoints_type, image_path, feature_id\n",
            );
            let mut id = 0usize;
            for ((f, p), frame_points) in frames.iter().zip(&all_paths).zip(&points) {
                if f.split != Split::Train {
                    continue;
                }
                let image = p.image.trim_start_matches(&prefix);
                for (k, q) in frame_points.iter().enumerate() {
                    pts.push_str(&format!(
                        "{}, {}, {}, {}, {}, {}\n",
                        q.xyz.x, q.xyz.y, q.xyz.z, q.rgb[0], q.rgb[1], q.rgb[2]
                    ));
                    obs.push_str(&format!("{id}, grid, {image}, {k}\n"));
                    id += 1;
                }
            }
            let rec = out.join("mapping/reconstruction");
            std::fs::create_dir_all(&rec).map_err(io(&rec))?;
            write_atomic(&rec.join("points3d.txt"), pts.as_bytes())?;
            write_atomic(&rec.join("observations.txt"), obs.as_bytes())?;
        }
        OutputFormat::Cambridge => {
            for (split, file) in [
                (Split::Train, "dataset_train.txt"),
                (Split::Test, "dataset_test.txt"),
            ] {
                let mut text = String::from(CAMBRIDGE_HEADER);
                for (f, p) in frames.iter().zip(&all_paths) {
                    if f.split == split {
                        text.push_str(&cambridge_row(&p.image, &f.pose));
                    }
                }
                write_atomic(&out.join(file), text.as_bytes())?;
            }
            let names: Vec<&str> = all_paths.iter().map(|p| p.image.as_str()).collect();
            let model = nvm_model(&camera, &frames, &names, &points);
            reloc_data::nvm::write_nvm(&out.join("reconstruction.nvm"), &model)?;
        }
        OutputFormat::SevenScenes => {
            // The original has no intrinsics file; some copies ship one, and reloc-data reads it.
            let k = camera.k();
            let mut text = String::new();
            for r in 0..3 {
                let row: Vec<String> = (0..3).map(|c| format!("{:.9}", k[(r, c)])).collect();
                text.push_str(&row.join(" "));
                text.push('\n');
            }
            write_atomic(&out.join("camera-intrinsics.txt"), text.as_bytes())?;
            let mut seqs: BTreeMap<usize, Split> = BTreeMap::new();
            for f in &frames {
                seqs.insert(f.sequence_index + 1, f.split);
            }
            for (split, file) in [
                (Split::Train, "TrainSplit.txt"),
                (Split::Test, "TestSplit.txt"),
            ] {
                let mut text = String::new();
                for (k, s) in &seqs {
                    if *s == split {
                        text.push_str(&format!("sequence{k}\r\n"));
                    }
                }
                write_atomic(&out.join(file), text.as_bytes())?;
            }
        }
    }

    let seconds = start.elapsed().as_secs_f64();
    let train_frames = frames.iter().filter(|f| f.split == Split::Train).count();
    Ok(GenerateSummary {
        out: out.to_path_buf(),
        format: opts.format,
        train_frames,
        test_frames: total - train_frames,
        depth_scale_m,
        mean_valid_depth_fraction: valid.iter().sum::<f64>() / valid.len().max(1) as f64,
        seconds,
        frames_per_second: total as f64 / seconds.max(1e-9),
    })
}

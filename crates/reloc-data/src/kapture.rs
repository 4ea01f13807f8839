//! kapture (naver/kapture, formats 1.0 and 1.1): the interchange layout of the field's
//! localisation pipelines (its converters bring 7-Scenes, 12-Scenes, RobotCar, Aachen, Gangnam
//! and COLMAP/NVM models into it).
//!
//! A kapture folder holds `sensors/` (or `mapping/sensors/` and `query/sensors/`: map and query
//! frames) with:
//! - `sensors.txt`: `sensor_id, name, sensor_type, [params]+`; cameras and depth sensors as
//!   `MODEL, width, height, params…` with the COLMAP models `SIMPLE_PINHOLE` (f cx cy),
//!   `PINHOLE` (fx fy cx cy), `SIMPLE_RADIAL` (f cx cy k), `RADIAL` (f cx cy k1 k2), `OPENCV`
//!   (fx fy cx cy k1 k2 p1 p2) and `FULL_OPENCV` (… k3 k4 k5 k6). reloc does not undistort: a
//!   distortion coefficient other than zero is refused, naming the model.
//! - `rigs.txt`: `rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz`, each sensor's pose in its rig
//!   as `sensor_from_rig`.
//! - `trajectories.txt`: `timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`, `device_from_world`
//!   (COLMAP's convention); a device is a sensor or a rig, and a sensor of a rig is at
//!   `sensor_from_world = sensor_from_rig · rig_from_world`.
//! - `records_camera.txt`: `timestamp, sensor_id, image_path`, and `records_depth.txt`:
//!   `timestamp, sensor_id, depth_map_path`, both relative to `records_data/`. A depth map is raw
//!   little-endian float32 in metres, sized by its sensor; 0 and non-finite values are invalid.
//!
//! Every camera record with a pose is a frame (`mapping/`: train, `query/`: test; a bare
//! `sensors/` folder is all map frames, with a warning: `reloc split` makes a test split). A
//! query without a pose is left out and counted (`LoadReport::skipped`). A frame's depth is the
//! depth record of its timestamp from a sensor with the camera's intrinsics and pose (registered),
//! else one of the same rig, reprojected into the camera on loading
//! ([`crate::registration::DepthRegistration`]); a listed depth file that is absent is passed
//! over (kapture's 7-Scenes converter lists `.depth.reg` files it does not write).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3};
use reloc_geometry::{PinholeCamera, Pose};

use crate::registration::DepthRegistration;
use crate::{DataError, DepthSource, Frame, LoadReport, Scene, Split};

/// Whether `dir` holds a kapture (`sensors/sensors.txt`, or `mapping/sensors/sensors.txt`).
pub fn looks_like_kapture(dir: &Path) -> bool {
    dir.join("sensors/sensors.txt").is_file() || dir.join("mapping/sensors/sensors.txt").is_file()
}

/// Reads the kapture in `dir` (see the module docs). `skip_bad`: a record that cannot be read
/// is left out and listed in `LoadReport::bad` instead of being an error.
pub fn open_kapture(dir: &Path, skip_bad: bool) -> Result<Scene, DataError> {
    let mut report = LoadReport::default();
    let mut frames = Vec::new();
    let parts: Vec<(PathBuf, Split)> = if dir.join("mapping/sensors/sensors.txt").is_file() {
        let mut p = vec![(dir.join("mapping/sensors"), Split::Train)];
        if dir.join("query/sensors/sensors.txt").is_file() {
            p.push((dir.join("query/sensors"), Split::Test));
        } else {
            report.warnings.push(format!(
                "{}: a mapping/ folder and no query/: no test frames (`reloc split` makes some)",
                dir.display()
            ));
        }
        p
    } else {
        report.warnings.push(format!(
            "{}: a bare sensors/ folder (no mapping/ and query/): every frame is a map frame (`reloc split` makes a test split)",
            dir.display()
        ));
        vec![(dir.join("sensors"), Split::Train)]
    };
    for (sensors_dir, split) in parts {
        let part = read_part(&sensors_dir, split, skip_bad, &mut report)?;
        frames.extend(part);
    }
    let mut seen = std::collections::HashSet::new();
    for f in &frames {
        if !seen.insert(f.name.as_str()) {
            return Err(DataError::Invalid {
                file: dir.display().to_string(),
                message: format!(
                    "two frames are named {} (in mapping/ and query/): names must tell frames apart",
                    f.name
                ),
            });
        }
    }
    if frames.is_empty() {
        return Err(DataError::Invalid {
            file: dir.display().to_string(),
            message: "no camera record with a pose".into(),
        });
    }
    Ok(Scene {
        name: dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "kapture".into()),
        root: dir.to_path_buf(),
        frames,
        report,
    })
}

/// Parses the text files of one `sensors/` folder (`sensors.txt`, `rigs.txt`,
/// `trajectories.txt`, `records_camera.txt`) as [`open_kapture`] does, without reading images or
/// depth: the number of camera records with a pose. For the fuzz target; every fault is an
/// error naming the file and line, never a panic.
pub fn parse_texts(
    sensors: &str,
    rigs: &str,
    trajectories: &str,
    records: &str,
) -> Result<usize, DataError> {
    let mut report = LoadReport::default();
    let sensors = parse_sensors(sensors, "sensors.txt")?;
    let rigs = parse_rigs(rigs, "rigs.txt", &sensors, &mut report)?;
    let poses = parse_trajectories(
        trajectories,
        "trajectories.txt",
        &sensors,
        &rigs,
        &mut report,
    )?;
    let posed = parse_records(records, "records_camera.txt")?
        .iter()
        .filter(|(_, ts, sensor, _)| sensor_pose(ts, sensor, &poses, &rigs).is_some())
        .count();
    Ok(posed)
}

/// One sensor of `sensors.txt`.
#[derive(Clone, Debug)]
struct Sensor {
    kind: String,
    /// Cameras and depth sensors.
    camera: Option<PinholeCamera>,
}

/// The lines of a kapture table: `(line number, trimmed comma-separated fields)`, after the
/// header comment `# kapture format: 1.0` or `1.1` on the first line.
fn table(path: &Path) -> Result<Vec<(usize, Vec<String>)>, DataError> {
    parse_table(&crate::text::read_text(path)?, &path.display().to_string())
}

/// The lines of a kapture table's `text` (from `file`, for messages): see [`table`].
pub fn parse_table(text: &str, file: &str) -> Result<Vec<(usize, Vec<String>)>, DataError> {
    let text = crate::text::strip_bom(text);
    let mut lines = text.lines();
    let first = lines.next().unwrap_or("").trim();
    let version = first
        .strip_prefix('#')
        .map(str::trim)
        .and_then(|h| h.strip_prefix("kapture format:"))
        .map(str::trim);
    match version {
        Some("1.0" | "1.1") => {}
        Some(v) => {
            return Err(DataError::parse(
                file,
                1,
                "header",
                format!("kapture format {v}: reloc reads 1.0 and 1.1"),
            ))
        }
        None => {
            return Err(DataError::parse(
                file,
                1,
                "header",
                format!("`{first}`: expected `# kapture format: 1.1` (or 1.0) as the first line"),
            ))
        }
    }
    Ok(lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| (i + 2, l.split(',').map(|f| f.trim().to_string()).collect()))
        .collect())
}

fn number(file: &str, line: usize, field: &str, v: Option<&String>) -> Result<f64, DataError> {
    crate::text::parse_f64(file, line, field, v.map(String::as_str))
}

/// The camera of `sensors.txt` fields `MODEL, width, height, params…` (from index 3).
fn camera(file: &str, line: usize, f: &[String]) -> Result<PinholeCamera, DataError> {
    let model = f.get(3).map(String::as_str).unwrap_or("");
    let size = |i: usize, name: &str| -> Result<u32, DataError> {
        let v: u32 = crate::text::parse_int(file, line, name, f.get(i).map(String::as_str))?;
        if v == 0 {
            return Err(DataError::parse(file, line, name, "must be positive"));
        }
        Ok(v)
    };
    let (width, height) = (size(4, "width")?, size(5, "height")?);
    let p = |i: usize, name: &str| number(file, line, name, f.get(6 + i));
    let (fx, fy, cx, cy, distortion): (f64, f64, f64, f64, Vec<f64>) = match model {
        "SIMPLE_PINHOLE" => {
            let fl = p(0, "f")?;
            (fl, fl, p(1, "cx")?, p(2, "cy")?, vec![])
        }
        "PINHOLE" => (p(0, "fx")?, p(1, "fy")?, p(2, "cx")?, p(3, "cy")?, vec![]),
        "SIMPLE_RADIAL" | "RADIAL" => {
            let fl = p(0, "f")?;
            let n = if model == "RADIAL" { 2 } else { 1 };
            let k = (0..n).map(|i| p(3 + i, "k")).collect::<Result<_, _>>()?;
            (fl, fl, p(1, "cx")?, p(2, "cy")?, k)
        }
        "OPENCV" | "FULL_OPENCV" => {
            let n = if model == "OPENCV" { 4 } else { 8 };
            let k = (0..n).map(|i| p(4 + i, "distortion")).collect::<Result<_, _>>()?;
            (p(0, "fx")?, p(1, "fy")?, p(2, "cx")?, p(3, "cy")?, k)
        }
        other => {
            return Err(DataError::parse(
                file,
                line,
                "model",
                format!("camera model `{other}`: reloc reads SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV and FULL_OPENCV"),
            ))
        }
    };
    if distortion.iter().any(|k| *k != 0.0) {
        return Err(DataError::parse(
            file,
            line,
            "model",
            format!(
                "a {model} camera with distortion {distortion:?}: reloc does not undistort (its warping and PnP assume a pinhole); undistort the images first (e.g. kapture's `kapture_export_colmap` + COLMAP's image_undistorter) and give PINHOLE"
            ),
        ));
    }
    PinholeCamera::new(width, height, fx, fy, cx, cy)
        .map_err(|e| DataError::parse(file, line, "f", e.to_string()))
}

fn read_sensors(path: &Path) -> Result<HashMap<String, Sensor>, DataError> {
    parse_sensors(&crate::text::read_text(path)?, &path.display().to_string())
}

/// `sensors.txt`'s `text` (from `file`): sensor id → its type and camera.
fn parse_sensors(text: &str, file: &str) -> Result<HashMap<String, Sensor>, DataError> {
    let file = file.to_string();
    let mut sensors = HashMap::new();
    for (line, f) in parse_table(text, &file)? {
        let id = f.first().cloned().unwrap_or_default();
        let kind = f.get(2).cloned().unwrap_or_default();
        if id.is_empty() || kind.is_empty() {
            return Err(DataError::parse(
                &file,
                line,
                "sensor_type",
                "expected `sensor_id, name, sensor_type, …`",
            ));
        }
        let cam = match kind.as_str() {
            "camera" | "depth" => Some(camera(&file, line, &f)?),
            _ => None,
        };
        if sensors
            .insert(id.clone(), Sensor { kind, camera: cam })
            .is_some()
        {
            return Err(DataError::parse(
                &file,
                line,
                "sensor_id",
                format!("sensor `{id}` is defined twice"),
            ));
        }
    }
    Ok(sensors)
}

/// `qw, qx, qy, qz, tx, ty, tz` from `f[at..]` as a transform (quaternion normalised; a
/// non-unit one is counted and warned about).
fn transform(
    file: &str,
    line: usize,
    f: &[String],
    at: usize,
    report: &mut LoadReport,
) -> Result<Isometry3<f64>, DataError> {
    let names = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"];
    let mut v = [0.0; 7];
    for (i, name) in names.iter().enumerate() {
        v[i] = number(file, line, name, f.get(at + i))?;
    }
    let q = reloc_geometry::unit_quaternion_wxyz(v[0], v[1], v[2], v[3])
        .map_err(|e| DataError::parse(file, line, "qw", e.to_string()))?;
    if q.was_non_unit(1e-3) {
        report.non_unit_quaternions += 1;
        report.warnings.push(format!(
            "{file}:{line}: quaternion norm {:.4}, normalised",
            q.input_norm
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(v[4], v[5], v[6]),
        q.quaternion,
    ))
}

/// `rigs.txt`: `(rig, sensor) → sensor_from_rig` (no file: no rigs).
fn read_rigs(
    path: &Path,
    sensors: &HashMap<String, Sensor>,
    report: &mut LoadReport,
) -> Result<HashMap<(String, String), Isometry3<f64>>, DataError> {
    if !path.is_file() {
        return Ok(HashMap::new());
    }
    let file = path.display().to_string();
    parse_rigs(&crate::text::read_text(path)?, &file, sensors, report)
}

/// `rigs.txt`'s `text` (from `file`): see [`read_rigs`].
fn parse_rigs(
    text: &str,
    file: &str,
    sensors: &HashMap<String, Sensor>,
    report: &mut LoadReport,
) -> Result<HashMap<(String, String), Isometry3<f64>>, DataError> {
    let mut rigs = HashMap::new();
    for (line, f) in parse_table(text, file)? {
        let rig = f.first().cloned().unwrap_or_default();
        let sensor = f.get(1).cloned().unwrap_or_default();
        if !sensors.contains_key(&sensor) {
            return Err(DataError::parse(
                file,
                line,
                "sensor_id",
                format!("rig `{rig}` names sensor `{sensor}`, which sensors.txt does not define"),
            ));
        }
        let t = transform(file, line, &f, 2, report)?;
        rigs.insert((rig, sensor), t);
    }
    Ok(rigs)
}

/// `trajectories.txt`: `(timestamp, device) → device_from_world` (no file: no poses).
fn read_trajectories(
    path: &Path,
    sensors: &HashMap<String, Sensor>,
    rigs: &HashMap<(String, String), Isometry3<f64>>,
    report: &mut LoadReport,
) -> Result<HashMap<(String, String), Isometry3<f64>>, DataError> {
    if !path.is_file() {
        return Ok(HashMap::new());
    }
    let file = path.display().to_string();
    parse_trajectories(&crate::text::read_text(path)?, &file, sensors, rigs, report)
}

/// `trajectories.txt`'s `text` (from `file`): see [`read_trajectories`].
fn parse_trajectories(
    text: &str,
    file: &str,
    sensors: &HashMap<String, Sensor>,
    rigs: &HashMap<(String, String), Isometry3<f64>>,
    report: &mut LoadReport,
) -> Result<HashMap<(String, String), Isometry3<f64>>, DataError> {
    let mut poses = HashMap::new();
    for (line, f) in parse_table(text, file)? {
        let ts = f.first().cloned().unwrap_or_default();
        let device = f.get(1).cloned().unwrap_or_default();
        if !sensors.contains_key(&device) && !rigs.keys().any(|(r, _)| *r == device) {
            return Err(DataError::parse(
                file,
                line,
                "device_id",
                format!("a pose for `{device}`, which is neither a sensor nor a rig"),
            ));
        }
        let t = transform(file, line, &f, 2, report)?;
        poses.insert((ts, device), t);
    }
    Ok(poses)
}

/// `records_*.txt`: `(line, timestamp, sensor, path)`, each path checked to stay inside
/// `records_data/` (no file: no records).
fn read_records(path: &Path) -> Result<Vec<(usize, String, String, String)>, DataError> {
    if !path.is_file() {
        return Ok(Vec::new());
    }
    parse_records(&crate::text::read_text(path)?, &path.display().to_string())
}

/// A records file's `text` (from `file`): see [`read_records`].
fn parse_records(
    text: &str,
    file: &str,
) -> Result<Vec<(usize, String, String, String)>, DataError> {
    let mut out = Vec::new();
    for (line, f) in parse_table(text, file)? {
        let (Some(ts), Some(sensor), Some(rel)) = (f.first(), f.get(1), f.get(2)) else {
            return Err(DataError::parse(
                file,
                line,
                "path",
                "expected `timestamp, sensor_id, path`",
            ));
        };
        if let Some(why) = crate::safe_path::name_fault(rel) {
            return Err(DataError::parse(
                file,
                line,
                "path",
                format!("`{rel}`: {why}"),
            ));
        }
        out.push((line, ts.clone(), sensor.clone(), rel.clone()));
    }
    Ok(out)
}

/// `sensor_from_world` of `sensor` at `ts`: its own trajectory, else its rig's composed with
/// the rig's transform.
fn sensor_pose(
    ts: &str,
    sensor: &str,
    trajectories: &HashMap<(String, String), Isometry3<f64>>,
    rigs: &HashMap<(String, String), Isometry3<f64>>,
) -> Option<Isometry3<f64>> {
    if let Some(p) = trajectories.get(&(ts.to_string(), sensor.to_string())) {
        return Some(*p);
    }
    rigs.iter()
        .filter(|((_, s), _)| s == sensor)
        .find_map(|((rig, _), sensor_from_rig)| {
            trajectories
                .get(&(ts.to_string(), rig.clone()))
                .map(|rig_from_world| sensor_from_rig * rig_from_world)
        })
}

/// `sensor_from_rig` of `sensor` with the rig it shares with `other`, for both.
fn shared_rig<'a>(
    sensor: &str,
    other: &str,
    rigs: &'a HashMap<(String, String), Isometry3<f64>>,
) -> Option<(&'a Isometry3<f64>, &'a Isometry3<f64>)> {
    rigs.iter()
        .filter(|((_, s), _)| s == sensor)
        .find_map(|((rig, _), a)| rigs.get(&(rig.clone(), other.to_string())).map(|b| (a, b)))
}

/// The frames of one `sensors/` folder.
fn read_part(
    sensors_dir: &Path,
    split: Split,
    skip_bad: bool,
    report: &mut LoadReport,
) -> Result<Vec<Frame>, DataError> {
    let sensors = read_sensors(&sensors_dir.join("sensors.txt"))?;
    let rigs = read_rigs(&sensors_dir.join("rigs.txt"), &sensors, report)?;
    let trajectories = read_trajectories(
        &sensors_dir.join("trajectories.txt"),
        &sensors,
        &rigs,
        report,
    )?;
    let cameras_file = sensors_dir.join("records_camera.txt");
    if !cameras_file.is_file() {
        return Err(DataError::Layout {
            path: sensors_dir.to_path_buf(),
            message: "has no records_camera.txt: no images".into(),
        });
    }
    let data = sensors_dir.join("records_data");
    let depth_file = sensors_dir.join("records_depth.txt");
    let mut depth_by_ts: HashMap<String, Vec<(usize, String, String)>> = HashMap::new();
    for (line, ts, sensor, rel) in read_records(&depth_file)? {
        depth_by_ts.entry(ts).or_default().push((line, sensor, rel));
    }
    let source = cameras_file.display().to_string();
    let mut frames = Vec::new();
    let mut unposed = 0;
    for (line, ts, sensor, rel) in read_records(&cameras_file)? {
        let Some(cam) = sensors
            .get(&sensor)
            .and_then(|s| (s.kind == "camera").then_some(s.camera).flatten())
        else {
            let e = DataError::parse(
                &source,
                line,
                "sensor_id",
                format!("`{sensor}` is not a camera of sensors.txt"),
            );
            if skip_bad {
                report.bad.push(crate::Skipped::new(
                    format!("{source}:{line}"),
                    Some(&rel),
                    &e,
                ));
                continue;
            }
            return Err(e);
        };
        let Some(cam_from_world) = sensor_pose(&ts, &sensor, &trajectories, &rigs) else {
            unposed += 1;
            continue;
        };
        let depth = depth_by_ts
            .get(&ts)
            .and_then(|records| frame_depth(&sensor, &cam, records, &sensors, &rigs, &data));
        let pose =
            Pose::from_cam_from_world(cam_from_world.rotation, cam_from_world.translation.vector);
        frames.push(Frame {
            name: rel.clone(),
            image_path: data.join(&rel),
            pose,
            camera: cam,
            depth,
            split,
            sequence: rel
                .split('/')
                .next()
                .filter(|s| *s != rel)
                .map(str::to_string),
        });
    }
    if unposed > 0 {
        report.skipped += unposed;
        report.warnings.push(format!(
            "{source}: {unposed} camera records without a pose in trajectories.txt, left out"
        ));
    }
    Ok(frames)
}

/// The depth of camera `sensor` (`cam`) among the depth `records` of its timestamp: a depth
/// sensor with the camera's intrinsics and pose (registered), else one of the same rig,
/// reprojected into the camera; records whose file is absent are passed over.
fn frame_depth(
    sensor: &str,
    cam: &PinholeCamera,
    records: &[(usize, String, String)],
    sensors: &HashMap<String, Sensor>,
    rigs: &HashMap<(String, String), Isometry3<f64>>,
    data: &Path,
) -> Option<DepthSource> {
    let mut registered = None;
    let mut other = None;
    for (_, depth_sensor, rel) in records {
        let Some(depth_cam) = sensors
            .get(depth_sensor)
            .filter(|s| s.kind == "depth")
            .and_then(|s| s.camera)
        else {
            continue;
        };
        let path = data.join(rel);
        if !path.is_file() {
            continue;
        }
        let Some((cam_from_rig, depth_from_rig)) = shared_rig(sensor, depth_sensor, rigs) else {
            continue;
        };
        let colour_from_depth = cam_from_rig * depth_from_rig.inverse();
        let same_pose = colour_from_depth.translation.vector.norm() < 1e-9
            && colour_from_depth.rotation.angle() < 1e-9;
        if same_pose && depth_cam == *cam {
            registered.get_or_insert(DepthSource::RawF32 {
                path,
                width: depth_cam.width,
                height: depth_cam.height,
                registration: None,
            });
        } else {
            let m = colour_from_depth.to_homogeneous();
            let mut rt = [0.0; 12];
            for r in 0..3 {
                for c in 0..4 {
                    rt[r * 4 + c] = m[(r, c)];
                }
            }
            other.get_or_insert(DepthSource::RawF32 {
                path,
                width: depth_cam.width,
                height: depth_cam.height,
                registration: Some(Box::new(DepthRegistration {
                    depth_camera: depth_cam,
                    colour_camera: *cam,
                    colour_from_depth: rt,
                })),
            });
        }
    }
    registered.or(other)
}

/// The query camera records of the kapture at `dir` (`query/sensors/`, else `sensors/`): image
/// path → `(timestamp, sensor id)`; empty when `dir` is not a kapture.
pub fn query_records(dir: &Path) -> Result<HashMap<String, (String, String)>, DataError> {
    let file = [
        dir.join("query/sensors/records_camera.txt"),
        dir.join("sensors/records_camera.txt"),
    ]
    .into_iter()
    .find(|f| f.is_file());
    let Some(file) = file else {
        return Ok(HashMap::new());
    };
    Ok(read_records(&file)?
        .into_iter()
        .map(|(_, ts, sensor, rel)| (rel, (ts, sensor)))
        .collect())
}

/// A kapture 1.1 `trajectories.txt` of `(timestamp, device, pose)` rows (`cam_from_world`).
pub fn format_trajectories(rows: &[(String, String, Pose)]) -> String {
    use crate::text::fmt_f64;
    let mut s =
        String::from("# kapture format: 1.1\n# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n");
    for (ts, device, pose) in rows {
        let (q, t) = pose.cam_from_world();
        let [w, x, y, z] = reloc_geometry::quaternion_to_wxyz(&q);
        let v: Vec<String> = [w, x, y, z, t.x, t.y, t.z]
            .iter()
            .map(|v| fmt_f64(*v))
            .collect();
        s.push_str(&format!("{ts}, {device}, {}\n", v.join(", ")));
    }
    s
}

/// The 3-D points each image observes in the kapture reconstruction under `dir`
/// (`reconstruction/`, else `mapping/reconstruction/`): `points3d.txt` (`X, Y, Z, R, G, B`, a
/// point's id its row) and `observations.txt` (`point3d_id, [keypoints_type,] image_path,
/// feature_id`, kapture 1.1 and 1.0). Image path → the world points it observes, in the file's
/// order. Keypoint files are not read: a map keypoint takes the nearest projected point.
pub fn read_reconstruction_points(
    dir: &Path,
) -> Result<HashMap<String, Vec<nalgebra::Vector3<f64>>>, DataError> {
    let rec = [
        dir.join("reconstruction"),
        dir.join("mapping/reconstruction"),
    ]
    .into_iter()
    .find(|d| d.join("points3d.txt").is_file())
    .ok_or_else(|| DataError::Layout {
        path: dir.to_path_buf(),
        message: "has no reconstruction/points3d.txt (nor mapping/reconstruction/)".into(),
    })?;
    let points_file = rec.join("points3d.txt");
    let pf = points_file.display().to_string();
    let mut points = Vec::new();
    for (line, f) in table(&points_file)? {
        let xyz = nalgebra::Vector3::new(
            number(&pf, line, "X", f.first())?,
            number(&pf, line, "Y", f.get(1))?,
            number(&pf, line, "Z", f.get(2))?,
        );
        points.push(xyz);
    }
    let obs_file = rec.join("observations.txt");
    let of = obs_file.display().to_string();
    let mut seen: HashMap<String, Vec<nalgebra::Vector3<f64>>> = HashMap::new();
    for (line, f) in table(&obs_file)? {
        let id: usize =
            crate::text::parse_int(&of, line, "point3d_id", f.first().map(String::as_str))?;
        // 1.1: point3d_id, keypoints_type, image_path, feature_id; 1.0: no keypoints_type.
        let image = match f.len() {
            4 => &f[2],
            3 => &f[1],
            n => {
                return Err(DataError::parse(
                    &of,
                    line,
                    "image_path",
                    format!(
                    "{n} fields: expected `point3d_id, [keypoints_type,] image_path, feature_id`"
                ),
                ))
            }
        };
        let Some(xyz) = points.get(id) else {
            return Err(DataError::parse(
                &of,
                line,
                "point3d_id",
                format!("point {id}, but points3d.txt has {}", points.len()),
            ));
        };
        seen.entry(image.clone()).or_default().push(*xyz);
    }
    Ok(seen)
}

/// One frame for [`write_sensors`]: its timestamp, pose, and image and depth paths relative to
/// `records_data/`.
#[derive(Clone, Debug)]
pub struct RecordOut {
    pub timestamp: u64,
    pub pose: Pose,
    pub image: String,
    pub depth: Option<String>,
}

/// Writes a kapture 1.1 `sensors/` folder's text files into `dir` (the images and depth maps
/// are the caller's, under `dir/records_data/`): one pinhole `camera` and a `depth` sensor of
/// the same intrinsics on one rig `rig` at the camera (so the depth is registered), the rig's
/// trajectory (`cam_from_world`) and the records. [`open_kapture`] reads it back.
pub fn write_sensors(
    dir: &Path,
    camera: &PinholeCamera,
    records: &[RecordOut],
) -> Result<(), DataError> {
    use crate::text::fmt_f64;
    let header = "# kapture format: 1.1\n";
    let c = camera;
    let params = format!(
        "PINHOLE, {}, {}, {}, {}, {}, {}",
        c.width,
        c.height,
        fmt_f64(c.fx),
        fmt_f64(c.fy),
        fmt_f64(c.cx),
        fmt_f64(c.cy)
    );
    let sensors = format!(
        "{header}# sensor_id, name, sensor_type, [sensor_params]+\ncamera, camera, camera, {params}\ndepth, depth, depth, {params}\n"
    );
    let rigs = format!(
        "{header}# rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz\nrig, camera, 1, 0, 0, 0, 0, 0, 0\nrig, depth, 1, 0, 0, 0, 0, 0, 0\n"
    );
    let trajectories = format_trajectories(
        &records
            .iter()
            .map(|r| (r.timestamp.to_string(), "rig".to_string(), r.pose))
            .collect::<Vec<_>>(),
    );
    let mut cameras = format!("{header}# timestamp, device_id, image_path\n");
    let mut depths = format!("{header}# timestamp, device_id, depth_map_path\n");
    for r in records {
        cameras.push_str(&format!("{}, camera, {}\n", r.timestamp, r.image));
        if let Some(d) = &r.depth {
            depths.push_str(&format!("{}, depth, {d}\n", r.timestamp));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    for (file, text) in [
        ("sensors.txt", sensors),
        ("rigs.txt", rigs),
        ("trajectories.txt", trajectories),
        ("records_camera.txt", cameras),
        ("records_depth.txt", depths),
    ] {
        crate::reloc_layout::write_atomic(&dir.join(file), text.as_bytes())?;
    }
    Ok(())
}

/// `depth` as a kapture depth map: little-endian float32 metres, 0 where invalid.
pub fn encode_raw_depth(depth: &reloc_geometry::DepthMap) -> Vec<u8> {
    depth
        .depth_m
        .iter()
        .flat_map(|d| {
            let v = if d.is_finite() && *d > 0.0 { *d } else { 0.0 };
            v.to_le_bytes()
        })
        .collect()
}

/// A kapture depth map: `width × height` little-endian float32 metres (0 and non-finite
/// values invalid, stored as 0).
pub fn read_raw_depth(
    path: &Path,
    width: u32,
    height: u32,
) -> Result<reloc_geometry::DepthMap, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let n = width as usize * height as usize;
    if bytes.len() != n * 4 {
        return Err(DataError::Invalid {
            file: path.display().to_string(),
            message: format!(
                "{} bytes, but a {width}x{height} float32 depth map has {} (another sensor's size, or a truncated file)",
                bytes.len(),
                n * 4
            ),
        });
    }
    let depth_m = bytes
        .chunks_exact(4)
        .map(|b| {
            let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            if v.is_finite() && v > 0.0 {
                v
            } else {
                0.0
            }
        })
        .collect();
    Ok(reloc_geometry::DepthMap {
        width,
        height,
        depth_m,
    })
}

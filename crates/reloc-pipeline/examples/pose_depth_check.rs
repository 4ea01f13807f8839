//! Do a dataset's map poses and its depth agree? For pairs of training frames `(i, i + gap)`,
//! every 8th pixel of frame i's metric depth is lifted to the world with frame i's pose and
//! projected into frame i + gap with its pose; where it lands on valid depth, the relative
//! depth residual `|z_projected − z_measured| / z_measured` is kept. Prints the median and the
//! share within 2% per pair step, over all pairs. Poses that disagree with each other (drift,
//! a depth camera's pose used for the colour camera) raise the residual; a consistent
//! reconstruction with registered depth lowers it.
//!
//! Usage: `cargo run --release -p reloc-pipeline --example pose_depth_check -- DATASET [GAP]
//! [EVERY]` (default gap 10 frames, every 10th frame as i).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reloc_data::Split;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene = reloc_data::open(std::path::Path::new(&args[1])).expect("dataset");
    let gap: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(10);
    let every: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(10);
    let map: Vec<&reloc_data::Frame> = scene.split(Split::Train).collect();
    let mut residuals: Vec<f64> = Vec::new();
    for i in (0..map.len().saturating_sub(gap)).step_by(every) {
        let (a, b) = (map[i], map[i + gap]);
        let (da, db) = (
            reloc_data::load_frame_depth(a).expect("depth"),
            reloc_data::load_frame_depth(b).expect("depth"),
        );
        // The depth maps may be smaller than the colour camera: scale the camera to them.
        let ca = a.camera.resized(da.width, da.height);
        let cb = b.camera.resized(db.width, db.height);
        for y in (0..da.height).step_by(8) {
            for x in (0..da.width).step_by(8) {
                if !da.is_valid(x, y) {
                    continue;
                }
                let z = da.get(x, y) as f64;
                let w = a
                    .pose
                    .world_from_cam_point(&ca.unproject(x as f64, y as f64, z));
                let pb = b.pose.cam_from_world_point(&w);
                let Some(uv) = cb.project(&pb) else { continue };
                let (u, v) = (uv.x.round(), uv.y.round());
                if u < 0.0 || v < 0.0 || u >= db.width as f64 || v >= db.height as f64 {
                    continue;
                }
                if !db.is_valid(u as u32, v as u32) {
                    continue;
                }
                let zb = db.get(u as u32, v as u32) as f64;
                residuals.push((pb.z - zb).abs() / zb);
            }
        }
    }
    residuals.sort_by(f64::total_cmp);
    let n = residuals.len().max(1);
    let within = residuals.iter().filter(|r| **r <= 0.02).count();
    println!(
        "{}: {} frame pairs {gap} apart, {} depth samples: median relative depth residual {:.4}, {:.1}% within 2%",
        args[1],
        map.len().saturating_sub(gap).div_ceil(every),
        residuals.len(),
        residuals.get(n / 2).copied().unwrap_or(f64::NAN),
        100.0 * within as f64 / n as f64
    );
}

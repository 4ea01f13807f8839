//! Diagnostic for the correspondence head (issue 35): the untrained head (identity projection,
//! assignment-mass weights) on each test query and the NN a predictions file names, XFeat's
//! dense descriptors of both at 320x192 pooled to the head's grid, the NN's dataset depth.
//! Prints the median errors of the NN's pose and of the head's. Usage:
//! correspondence_probe DATASET PREDICTIONS.json XFEAT.pt [STRIDE] [TEMPERATURE] [GRID_H GRID_W]
//! (`MATCH_WINDOW=N`, `ITERATIONS=N`, `ROBUST_SCALE=S`, `ROBUST_START=S`: the head's settings)
#![allow(clippy::unwrap_used, clippy::expect_used)]
use burn::tensor::{Device, Tensor, TensorData};
use reloc_data::Split;
use reloc_geometry::{compose_relative, translation_from_nn_frame, RelativePose};
use std::collections::HashMap;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let scene = reloc_data::open(std::path::Path::new(&a[1])).unwrap();
    let preds: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&a[2]).unwrap()).unwrap();
    let device = Device::flex();
    let net = reloc_model::xfeat::load(&a[3], &device)
        .unwrap()
        .fold_batchnorm();
    let stride: usize = a.get(4).map(|s| s.parse().unwrap()).unwrap_or(5);
    let mut cfg = reloc_model::correspondence::CorrespondenceConfig::cpu();
    if let Some(t) = a.get(5) {
        cfg.temperature = t.parse().unwrap();
    }
    if let (Some(h), Some(w)) = (a.get(6), a.get(7)) {
        cfg.grid = [h.parse().unwrap(), w.parse().unwrap()];
    }
    if let Ok(w) = std::env::var("MATCH_WINDOW") {
        cfg.match_window = w.parse().unwrap();
    }
    if let Ok(n) = std::env::var("ITERATIONS") {
        cfg.iterations = n.parse().unwrap();
    }
    if let Ok(r) = std::env::var("ROBUST_SCALE") {
        cfg.robust_scale = r.parse().unwrap();
    }
    if let Ok(r) = std::env::var("ROBUST_START") {
        cfg.robust_scale_start = r.parse().unwrap();
    }
    let head = cfg.init(&device).unwrap();
    let frames: HashMap<&str, &reloc_data::Frame> =
        scene.frames.iter().map(|f| (f.name.as_str(), f)).collect();
    let (xw, xh) = (320usize, 192usize);
    let desc = |f: &reloc_data::Frame| -> Vec<f32> {
        let rgb = reloc_data::load_rgb(&f.image_path).unwrap();
        let rgb = image::imageops::resize(
            &rgb,
            xw as u32,
            xh as u32,
            image::imageops::FilterType::Triangle,
        );
        let grey = reloc_model::xfeat::detect::grey_from_rgb(rgb.as_raw());
        let (d, wc, hc) =
            reloc_model::xfeat::detect::dense_descriptors(&net, &grey, xw, xh, &device)
                .unwrap()
                .unwrap();
        // Average-pool [64, hc, wc] to the grid.
        let [gh, gw] = cfg.grid;
        let mut out = vec![0.0f32; 64 * gh * gw];
        for c in 0..64 {
            for y in 0..hc {
                for x in 0..wc {
                    let (r, k) = (y * gh / hc, x * gw / wc);
                    out[c * gh * gw + r * gw + k] += d[c * hc * wc + y * wc + x];
                }
            }
        }
        out
    };
    let (mut e_nn, mut e_head, mut r_nn, mut r_head) = (vec![], vec![], vec![], vec![]);
    let list = preds["predictions"].as_array().unwrap();
    let t0 = std::time::Instant::now();
    for p in list.iter().step_by(stride) {
        let q = frames[p["name"].as_str().unwrap()];
        let n = frames[p["nn"].as_str().unwrap()];
        assert!(q.split == Split::Test);
        let depth = reloc_data::load_frame_depth(n).unwrap();
        let geo = reloc_train::cells::cell_geometry(&depth, &n.camera, cfg.grid);
        let [gh, gw] = cfg.grid;
        let t4 = |v: Vec<f32>, c: usize| {
            Tensor::<4>::from_data(TensorData::new(v, [1, c, gh, gw]), &device)
        };
        let (t, r) = head.forward(t4(desc(q), 64), t4(desc(n), 64), t4(geo, 6));
        let t: Vec<f32> = t.into_data().try_to_vec().unwrap();
        let r: Vec<f32> = r.into_data().try_to_vec().unwrap();
        let rel = RelativePose {
            rotation: nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
                r[0] as f64,
                r[1] as f64,
                r[2] as f64,
                r[3] as f64,
            )),
            translation_world: translation_from_nn_frame(
                &n.pose,
                &nalgebra::Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64),
            ),
        };
        let est = compose_relative(&n.pose, &rel);
        e_nn.push(reloc_geometry::translation_error_m(&n.pose, &q.pose));
        e_head.push(reloc_geometry::translation_error_m(&est, &q.pose));
        r_nn.push(reloc_geometry::rotation_error_deg(&n.pose, &q.pose));
        r_head.push(reloc_geometry::rotation_error_deg(&est, &q.pose));
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let frac = e_head.iter().zip(&e_nn).filter(|(h, n)| h < n).count() as f64 / e_nn.len() as f64;
    println!(
        "{} queries ({:.1} s): NN {:.2} m / {:.1} deg; head {:.2} m / {:.1} deg; head better in translation for {:.0}%",
        e_nn.len(),
        t0.elapsed().as_secs_f64(),
        med(&mut e_nn),
        med(&mut r_nn),
        med(&mut e_head),
        med(&mut r_head),
        frac * 100.0
    );
}

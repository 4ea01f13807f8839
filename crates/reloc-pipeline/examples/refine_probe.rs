//! Diagnostic: for each test frame, match it with the map frames nearest its ground-truth pose,
//! and compare the reprojection residuals of the 2D-3D matches under the ground-truth pose and
//! under the PnP solution. Usage: refine_probe DATASET [K]
#![allow(clippy::unwrap_used, clippy::expect_used)]
use reloc_data::Split;
use reloc_refine::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene = reloc_data::open(std::path::Path::new(&args[1])).unwrap();
    let k: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(3);
    let cfg = RefineConfig {
        detector: Detector::Orb,
        ..RefineConfig::indoor_orb()
    };
    let map: Vec<_> = scene.split(Split::Train).collect();
    let poses: Vec<_> = map.iter().map(|f| f.pose).collect();
    let load = |f: &reloc_data::Frame| {
        let (rgb, cam) = reloc_data::load_rgb_resized(&f.image_path, &f.camera, 480).unwrap();
        (image::DynamicImage::ImageRgb8(rgb).into_luma8(), cam)
    };
    for q in scene.split(Split::Test).step_by(10) {
        let (g, cam) = load(q);
        let qf = extract(&g, cfg.detector, cfg.max_features).unwrap();
        let near = pose_neighbours(&q.pose, &poses, k, 30.0);
        let mf: Vec<MapFeatures> = near
            .iter()
            .map(|&j| {
                let (mg, mc) = load(map[j]);
                let d = reloc_data::load_depth(map[j].depth.as_ref().unwrap()).unwrap();
                MapFeatures::new(&mg, &mc, &map[j].pose, &d, cfg.depth_edge_tolerance, &cfg)
                    .unwrap()
            })
            .collect();
        let refs: Vec<&MapFeatures> = mf.iter().collect();
        let corr = guided_correspondences(
            &qf,
            &cam,
            &q.pose,
            &refs,
            &RefineConfig {
                guided_radius_px: 30.0,
                ..cfg.clone()
            },
        );
        let (gt_in, gt_rmse) = pnp::score(&cam, &q.pose, &corr, 4.0);
        let s = solve(
            &cam,
            &corr,
            &SolveSettings {
                reproj_threshold_px: 4.0,
                ransac_iterations: 2000,
                confidence: 0.9999,
                lm_iterations: 50,
                seed: 1,
            },
        );
        match s {
            Ok(s) => println!(
                "{} nn {:?} dist {:.2} m: {} matches; GT {} inl rmse {:.2}; PnP {} inl rmse {:.2}, err {:.3} m {:.2} deg",
                q.name, near.iter().map(|&j| &map[j].name[14..20]).collect::<Vec<_>>(),
                (poses[near[0]].centre_world - q.pose.centre_world).norm(),
                corr.len(), gt_in.len(), gt_rmse, s.inliers.len(), s.rmse_px,
                reloc_geometry::translation_error_m(&s.pose, &q.pose), reloc_geometry::rotation_error_deg(&s.pose, &q.pose)
            ),
            Err(e) => println!("{}: {e}", q.name),
        }
    }
}

//! The pose bias of a dataset (paper Sec. 3.1, Fig. 1 and Fig. 2): [`analyze_scene`] computes
//! it (pure), [`write`] writes `analysis.json`, `analysis.txt` and the plots.

use std::path::Path;

use crate::error::{fs, Context, Result};
use reloc_data::{Scene, Split};
use reloc_geometry::stats::{
    circular_histogram, circular_modes, ground_extent_m, pose_uncovered_fraction,
    yaw_uncovered_fraction,
};
use reloc_geometry::{estimate_up, ground_basis, yaw_pitch_roll, Pose};
use serde::{Deserialize, Serialize};

use crate::plots::{histograms_png, trajectory_png, CameraSet};

/// Statistics of one split.
#[derive(Serialize, Deserialize, Debug, Clone)]
pub struct SplitStats {
    pub frames: usize,
    /// Counts of yaw in 10° bins from -180°.
    pub yaw_hist_10deg: Vec<usize>,
    pub yaw_modes_deg: Vec<f64>,
    #[serde(with = "reloc_geometry::json_f64")]
    pub pitch_mean_deg: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub pitch_std_deg: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub roll_mean_deg: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub roll_std_deg: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub height_std_m: f64,
}

/// The machine-readable result (`analysis.json`, `--json`).
#[derive(Serialize, Deserialize, Debug, Clone)]
pub struct Analysis {
    pub scene: String,
    pub frames_train: usize,
    pub frames_test: usize,
    pub up_world: [f64; 3],
    #[serde(with = "reloc_geometry::json_f64")]
    pub up_inlier_fraction: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub up_median_angle_deg: f64,
    pub train_yaw_modes_deg: Vec<f64>,
    #[serde(with = "reloc_geometry::json_f64")]
    pub test_yaw_uncovered_fraction: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub yaw_radius_deg: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub test_pose_uncovered_fraction: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub pose_radius_m: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub ground_extent_m: f64,
    pub train: Option<SplitStats>,
    pub test: Option<SplitStats>,
    /// The `auto` Out-of-Distribution spreads estimated from the training poses.
    pub ood_auto: Option<reloc_synth::sampler::OodEstimate>,
    /// Preset used for the sampled-coverage statistic (`outdoor` when the ground extent exceeds
    /// 20 m, else `indoor`).
    pub ood_preset: String,
    /// `test_yaw_uncovered_fraction` against the training yaws plus 4 Out-of-Distribution samples
    /// per training pose (seed 0).
    #[serde(with = "reloc_geometry::json_f64")]
    pub test_yaw_uncovered_fraction_with_ood: f64,
    pub non_unit_quaternions: usize,
    pub skipped_entries: usize,
    pub warnings: Vec<String>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

/// Training-yaw mode detection parameters: kernel bandwidth 4°, peaks at least 25% of the
/// highest, at least 30° apart.
pub fn yaw_modes(yaws: &[f64]) -> Vec<f64> {
    let mut m = circular_modes(yaws, 4.0, 0.25, 30.0);
    m.sort_by(f64::total_cmp);
    m
}

struct Angles {
    yaw: Vec<f64>,
    pitch: Vec<f64>,
    roll: Vec<f64>,
    height: Vec<f64>,
}

fn angles(poses: &[Pose], up: &nalgebra::Vector3<f64>) -> Angles {
    let ypr: Vec<_> = poses
        .iter()
        .map(|p| yaw_pitch_roll(&p.world_from_cam, up))
        .collect();
    Angles {
        yaw: ypr.iter().map(|a| a.yaw_deg).collect(),
        pitch: ypr.iter().map(|a| a.pitch_deg).collect(),
        roll: ypr.iter().map(|a| a.roll_deg).collect(),
        height: poses.iter().map(|p| p.centre_world.dot(up)).collect(),
    }
}

fn split_stats(a: &Angles) -> Option<SplitStats> {
    if a.yaw.is_empty() {
        return None;
    }
    let (pm, ps) = mean_std(&a.pitch);
    let (rm, rs) = mean_std(&a.roll);
    let (_, hs) = mean_std(&a.height);
    Some(SplitStats {
        frames: a.yaw.len(),
        yaw_hist_10deg: circular_histogram(&a.yaw, 10.0),
        yaw_modes_deg: yaw_modes(&a.yaw),
        pitch_mean_deg: pm,
        pitch_std_deg: ps,
        roll_mean_deg: rm,
        roll_std_deg: rs,
        height_std_m: hs,
    })
}

/// Analyse a scene (pure: no files written).
pub fn analyze_scene(
    scene: &Scene,
    yaw_radius_deg: f64,
    radius_m: Option<f64>,
) -> Result<(Analysis, AnglesBySplit)> {
    let all: Vec<Pose> = scene.frames.iter().map(|f| f.pose).collect();
    let up = estimate_up(&all).context("estimating the up vector")?;
    let u = up.up_world;
    let train: Vec<Pose> = scene.split(Split::Train).map(|f| f.pose).collect();
    let test: Vec<Pose> = scene.split(Split::Test).map(|f| f.pose).collect();
    let at = angles(&train, &u);
    let ae = angles(&test, &u);
    let extent = ground_extent_m(if train.is_empty() { &test } else { &train }, &u);
    let radius_m = radius_m.unwrap_or(0.05 * extent);
    let preset = reloc_synth::ScenePreset::from_extent_m(extent);
    let (ood_preset, ood_cfg) = (preset.name(), preset.configs().1);
    let mut with_ood = at.yaw.clone();
    if !train.is_empty() {
        use rand::SeedableRng;
        let sampler = reloc_synth::OodSampler::new(ood_cfg, &train, &u);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for p in &train {
            for _ in 0..4 {
                let s = sampler.sample(p, &mut rng);
                with_ood.push(yaw_pitch_roll(&s.pose.world_from_cam, &u).yaw_deg);
            }
        }
    }
    let analysis = Analysis {
        scene: scene.name.clone(),
        frames_train: train.len(),
        frames_test: test.len(),
        up_world: [u.x, u.y, u.z],
        up_inlier_fraction: up.inlier_fraction,
        up_median_angle_deg: up.median_angle_deg,
        train_yaw_modes_deg: yaw_modes(&at.yaw),
        test_yaw_uncovered_fraction: yaw_uncovered_fraction(&at.yaw, &ae.yaw, yaw_radius_deg),
        yaw_radius_deg,
        test_pose_uncovered_fraction: pose_uncovered_fraction(
            &train,
            &test,
            &u,
            yaw_radius_deg,
            radius_m,
        ),
        pose_radius_m: radius_m,
        ground_extent_m: extent,
        train: split_stats(&at),
        test: split_stats(&ae),
        ood_auto: (!train.is_empty()).then(|| reloc_synth::estimate_ood_config(&train, &u)),
        ood_preset: ood_preset.into(),
        test_yaw_uncovered_fraction_with_ood: yaw_uncovered_fraction(
            &with_ood,
            &ae.yaw,
            yaw_radius_deg,
        ),
        non_unit_quaternions: scene.report.non_unit_quaternions,
        skipped_entries: scene.report.skipped,
        warnings: scene.report.warnings.clone(),
    };
    Ok((
        analysis,
        AnglesBySplit {
            train: at,
            test: ae,
            up: u,
            train_poses: train,
            test_poses: test,
        },
    ))
}

/// Per-split angles kept for plotting.
pub struct AnglesBySplit {
    train: Angles,
    test: Angles,
    up: nalgebra::Vector3<f64>,
    train_poses: Vec<Pose>,
    test_poses: Vec<Pose>,
}

fn text_histogram(h: &[usize]) -> String {
    let max = h.iter().copied().max().unwrap_or(0).max(1);
    let mut s = String::new();
    for (i, c) in h.iter().enumerate() {
        let lo = -180 + 10 * i as i64;
        let bar = "#".repeat((c * 40).div_ceil(max));
        s.push_str(&format!("  [{lo:>4},{:>4}) {c:>6} {bar}\n", lo + 10));
    }
    s
}

/// Write the plots of an analysis into `out`.
pub fn write_plots(out: &Path, a: &Analysis, ang: &AnglesBySplit) -> Result<()> {
    let series = |f: fn(&Angles) -> &Vec<f64>| -> Vec<(&str, &[f64])> {
        let mut v: Vec<(&str, &[f64])> = Vec::new();
        if !ang.train.yaw.is_empty() {
            v.push(("train", f(&ang.train).as_slice()));
        }
        if !ang.test.yaw.is_empty() {
            v.push(("test", f(&ang.test).as_slice()));
        }
        v
    };
    histograms_png(
        &out.join("yaw_hist.png"),
        &format!("{}: yaw about the estimated up vector", a.scene),
        "yaw (deg)",
        &series(|a| &a.yaw),
        -180.0,
        180.0,
        72,
    )?;
    histograms_png(
        &out.join("pitch_hist.png"),
        &format!("{}: pitch", a.scene),
        "pitch (deg)",
        &series(|a| &a.pitch),
        -45.0,
        45.0,
        60,
    )?;
    histograms_png(
        &out.join("roll_hist.png"),
        &format!("{}: roll", a.scene),
        "roll (deg)",
        &series(|a| &a.roll),
        -45.0,
        45.0,
        60,
    )?;
    let (e1, e2) = ground_basis(&ang.up);
    let set = |label: &'static str, poses: &[Pose], yaw: &[f64]| CameraSet {
        label,
        xy: poses
            .iter()
            .map(|p| (p.centre_world.dot(&e1), p.centre_world.dot(&e2)))
            .collect(),
        yaw_deg: yaw.to_vec(),
    };
    trajectory_png(
        &out.join("trajectory.png"),
        &format!("{}: camera centres and headings (bird's-eye)", a.scene),
        &[
            set("train", &ang.train_poses, &ang.train.yaw),
            set("test", &ang.test_poses, &ang.test.yaw),
        ],
    )?;
    Ok(())
}

/// Human-readable summary.
pub fn summary(a: &Analysis) -> String {
    let mut s = format!(
        "scene {}: {} train / {} test frames\nup vector (world): ({:.3}, {:.3}, {:.3})  [{:.0}% inliers, median deviation {:.1} deg]\n",
        a.scene, a.frames_train, a.frames_test, a.up_world[0], a.up_world[1], a.up_world[2],
        100.0 * a.up_inlier_fraction, a.up_median_angle_deg
    );
    if a.non_unit_quaternions + a.skipped_entries > 0 {
        s.push_str(&format!(
            "quirks: {} non-unit quaternions normalised, {} corrupt entries excluded\n",
            a.non_unit_quaternions, a.skipped_entries
        ));
    }
    let modes: Vec<String> = a
        .train_yaw_modes_deg
        .iter()
        .map(|m| format!("{m:.0}"))
        .collect();
    s.push_str(&format!(
        "training yaw modes (deg): [{}]\n",
        modes.join(", ")
    ));
    s.push_str(&format!(
        "test yaw with no training yaw within {:.1} deg: {:.1}%\n",
        a.yaw_radius_deg,
        100.0 * a.test_yaw_uncovered_fraction
    ));
    s.push_str(&format!(
        "test poses with no training pose within {:.1} m and {:.1} deg yaw: {:.1}%  (ground extent {:.1} m)\n",
        a.pose_radius_m, a.yaw_radius_deg, 100.0 * a.test_pose_uncovered_fraction, a.ground_extent_m
    ));
    s.push_str(&format!(
        "with 4 Out-of-Distribution samples ({}) per training pose: {:.1}% of test yaws uncovered\n",
        a.ood_preset,
        100.0 * a.test_yaw_uncovered_fraction_with_ood
    ));
    if let Some(e) = &a.ood_auto {
        let c = &e.config;
        s.push_str(&format!(
            "auto Out-of-Distribution spreads: yaw {:.1} / pitch {:.1} / roll {:.1} deg; large {:.2} m ground, {:.2} m height; small {:.2} m / {:.2} m  (widest empty yaw arc {:.0} deg)\n",
            c.sigma_yaw_deg, c.sigma_pitch_deg, c.sigma_roll_deg, c.large_ground_m, c.large_height_m, c.small_ground_m, c.small_height_m, e.widest_yaw_gap_deg
        ));
    }
    for (name, st) in [("train", &a.train), ("test", &a.test)] {
        if let Some(st) = st {
            s.push_str(&format!(
                "{name}: pitch {:.1} ± {:.1} deg, roll {:.1} ± {:.1} deg, height std {:.2} m; yaw histogram (10 deg bins):\n{}",
                st.pitch_mean_deg, st.pitch_std_deg, st.roll_mean_deg, st.roll_std_deg, st.height_std_m,
                text_histogram(&st.yaw_hist_10deg)
            ));
        }
    }
    s
}

/// Writes the analysis into `out`: `analysis.json` (machine-readable), `analysis.txt`
/// ([`summary`]) and the plots ([`write_plots`]).
pub fn write(out: &Path, analysis: &Analysis, angles: &AnglesBySplit) -> Result<()> {
    fs::create_dir_all(out)?;
    write_plots(out, analysis, angles)?;
    fs::write_json(&out.join("analysis.json"), analysis)?;
    fs::write(&out.join("analysis.txt"), summary(analysis))
}

//! Contact sheets of the built-in worlds: a few frames with their depth (log-depth colour map,
//! near = yellow, far = dark violet, invalid/sky = black), saved to `docs/images/world_street.png` and
//! `docs/images/world_room.png`.
//!
//! `cargo run --release -p reloc-world --example contact_sheet [-- OUT_DIR]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use image::{imageops, Rgb, RgbImage};
use reloc_data::Split;
use reloc_world::{plan_frames, render_with_light, Scene, WorldConfig};

/// A compact perceptual colour map (viridis-like, 5 stops).
fn colormap(t: f32) -> [u8; 3] {
    let stops: [[f32; 3]; 5] = [
        [0.267, 0.005, 0.329],
        [0.229, 0.322, 0.546],
        [0.128, 0.567, 0.551],
        [0.369, 0.789, 0.383],
        [0.993, 0.906, 0.144],
    ];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    let c: Vec<u8> = (0..3)
        .map(|k| ((stops[i][k] + (stops[i + 1][k] - stops[i][k]) * f) * 255.0) as u8)
        .collect();
    [c[0], c[1], c[2]]
}

fn sheet(
    preset: &str,
    w: u32,
    h: u32,
    picks: &[(Split, usize, usize)],
    (min_depth, max_depth): (f32, f32),
) -> RgbImage {
    let cfg = WorldConfig::preset(preset).unwrap().with_size(w, h);
    let scene = Scene::build(&cfg);
    let cam = cfg.camera();
    let frames = plan_frames(&cfg);
    let cols = 2u32;
    let rows = picks.len().div_ceil(cols as usize) as u32;
    let gap = 4;
    let mut out = RgbImage::from_pixel(
        cols * (2 * w + gap) + gap,
        rows * (h + gap) + gap,
        Rgb([255, 255, 255]),
    );
    for (k, &(split, seq, idx)) in picks.iter().enumerate() {
        let f = frames
            .iter()
            .filter(|f| f.split == split)
            .filter(|f| f.sequence_index == seq)
            .nth(idx)
            .unwrap();
        let (img, depth) = render_with_light(&scene, &cam, &f.pose, &f.light);
        let mut dimg = RgbImage::new(w, h);
        for (i, p) in dimg.pixels_mut().enumerate() {
            let d = depth.depth_m[i];
            // Inverse-depth colour map: near = bright.
            *p = if d > 0.0 && d < 65535.0 * cfg.depth_scale_m as f32 {
                Rgb(colormap(
                    1.0 - (d.ln() - min_depth.ln()) / (max_depth.ln() - min_depth.ln()),
                ))
            } else {
                Rgb([0, 0, 0])
            };
        }
        let (c, r) = (k as u32 % cols, k as u32 / cols);
        let x = gap + c * (2 * w + gap);
        let y = gap + r * (h + gap);
        imageops::overlay(&mut out, &img, x as i64, y as i64);
        imageops::overlay(&mut out, &dimg, (x + w) as i64, y as i64);
        let ypr =
            reloc_geometry::yaw_pitch_roll(&f.pose.world_from_cam, &reloc_geometry::Vector3::z());
        println!(
            "{preset} {}: {:?} centre ({:.1}, {:.1}, {:.2}) yaw {:.1} pitch {:.1}",
            f.name,
            f.split,
            f.pose.centre_world.x,
            f.pose.centre_world.y,
            f.pose.centre_world.z,
            ypr.yaw_deg,
            ypr.pitch_deg
        );
    }
    out
}

fn main() {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "docs/images".into());
    std::fs::create_dir_all(&dir).unwrap();
    let street = sheet(
        "street",
        224,
        126,
        &[
            (Split::Train, 0, 120),
            (Split::Train, 1, 200),
            (Split::Train, 2, 90),
            (Split::Train, 3, 300),
            (Split::Test, 4, 40),
            (Split::Test, 5, 210),
        ],
        (2.0f32, 330.0f32),
    );
    street.save(format!("{dir}/world_street.png")).unwrap();
    let room = sheet(
        "room",
        192,
        144,
        &[
            (Split::Train, 0, 50),
            (Split::Train, 1, 150),
            (Split::Train, 2, 250),
            (Split::Train, 3, 100),
            (Split::Test, 4, 80),
            (Split::Test, 5, 200),
        ],
        (0.5f32, 7.0f32),
    );
    room.save(format!("{dir}/world_room.png")).unwrap();
    println!("wrote {dir}/world_street.png and {dir}/world_room.png");
}

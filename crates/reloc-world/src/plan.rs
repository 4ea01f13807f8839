//! Camera trajectories, the shared part: the posed frame type a world is rendered from, the
//! seeded random streams, smooth noise and per-sequence light the worlds plan with. Knows no
//! particular world: [`crate::plan_frames`] (the dispatch on the config's world) is in `worlds`.

use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reloc_data::Split;
use reloc_geometry::Pose;
use serde::{Deserialize, Serialize};

use crate::config::LightingConfig;
use crate::scene::Light;

/// One frame to render: its name (`seq1/frame00001`), sequence, split, pose and light.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannedFrame {
    pub name: String,
    pub sequence: String,
    /// 0-based index of the sequence among all sequences (train first).
    pub sequence_index: usize,
    /// 0-based index of the frame within its sequence.
    pub frame_index: usize,
    pub split: Split,
    pub pose: Pose,
    pub light: Light,
}

/// A deterministic random stream for one purpose of one world.
pub fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// A smooth random function of `s in [0, 1]` with unit variance about 0: a sum of `k`
/// sinusoids with random frequencies (`f_lo..f_hi` cycles over `[0, 1]`) and phases.
#[derive(Clone, Debug)]
pub struct SmoothNoise {
    terms: Vec<(f64, f64, f64)>,
}

impl SmoothNoise {
    pub fn new(rng: &mut ChaCha8Rng, k: usize, f_lo: f64, f_hi: f64) -> Self {
        let k = k.max(1);
        let amp = (2.0 / k as f64).sqrt();
        let terms = (0..k)
            .map(|_| {
                (
                    rng.gen_range(f_lo..=f_hi),
                    rng.gen_range(0.0..std::f64::consts::TAU),
                    amp,
                )
            })
            .collect();
        Self { terms }
    }

    pub fn at(&self, s: f64) -> f64 {
        self.terms
            .iter()
            .map(|(f, ph, a)| a * (std::f64::consts::TAU * f * s + ph).sin())
            .sum()
    }

    /// Bound of `|at(s)|`.
    pub fn bound(&self) -> f64 {
        self.terms.iter().map(|t| t.2).sum()
    }
}

/// The light of sequence `index`.
pub fn sequence_light(cfg: &LightingConfig, seed: u64, index: usize) -> Light {
    let pick = |r: &mut ChaCha8Rng, [a, b]: [f64; 2]| {
        if cfg.vary_per_sequence && b > a {
            r.gen_range(a..=b)
        } else {
            0.5 * (a + b)
        }
    };
    let mut r = rng(seed, 1000 + index as u64);
    let az = pick(&mut r, cfg.sun_azimuth_deg);
    let el = pick(&mut r, cfg.sun_elevation_deg);
    let it = pick(&mut r, cfg.sun_intensity);
    let am = pick(&mut r, cfg.ambient);
    Light::from_angles(az, el, it, am)
}

/// Standard normal sample.
pub fn gauss(r: &mut ChaCha8Rng) -> f64 {
    use rand_distr::Distribution;
    rand_distr::StandardNormal.sample(r)
}

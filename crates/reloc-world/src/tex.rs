//! Building blocks of the procedural textures: integer hashing, value noise, box-filtered
//! pulse trains (exact anti-aliasing of stripes, grids and rectangles over a pixel footprint),
//! and colour arithmetic. All pure and deterministic.

/// Linear-ish RGB in `[0, 1]`.
pub type Rgb = [f32; 3];

pub fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

pub fn scale(a: Rgb, s: f32) -> Rgb {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub fn mul(a: Rgb, b: Rgb) -> Rgb {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}

/// splitmix64 finaliser.
pub fn hash64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Hash of a seed and two lattice coordinates (one multiply-xorshift round per input; good
/// enough for textures).
#[inline]
pub fn hash2(seed: u64, i: i64, j: i64) -> u64 {
    let mut h = seed
        ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 32;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^= h >> 29;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^ (h >> 32)
}

/// Uniform in `[0, 1)` from a hash.
pub fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Uniform in `[0, 1)` for a seed and two integers.
pub fn rand2(seed: u64, i: i64, j: i64) -> f32 {
    unit(hash2(seed, i, j))
}

/// `floor` without a libm call (the x86-64 baseline has no `roundsd`); exact for |x| < 2^52.
#[inline(always)]
pub fn ffloor(x: f64) -> f64 {
    let i = x as i64 as f64;
    if i > x {
        i - 1.0
    } else {
        i
    }
}

fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// 2D value noise in `[0, 1)`, lattice spacing 1.
pub fn value_noise(seed: u64, x: f64, y: f64) -> f32 {
    let (fx, fy) = (ffloor(x), ffloor(y));
    let (i, j) = (fx as i64, fy as i64);
    let (tx, ty) = (smooth(x - fx) as f32, smooth(y - fy) as f32);
    let a = rand2(seed, i, j);
    let b = rand2(seed, i + 1, j);
    let c = rand2(seed, i, j + 1);
    let d = rand2(seed, i + 1, j + 1);
    let ab = a + (b - a) * tx;
    let cd = c + (d - c) * tx;
    ab + (cd - ab) * ty
}

/// How much detail of feature size `feature` survives a footprint `fp` (1 = all, 0 = none).
pub fn detail(fp: f64, feature: f64) -> f32 {
    let r = fp / feature;
    (1.0 - (r - 0.25) / 0.75).clamp(0.0, 1.0) as f32
}

/// Value noise of period `feature` (metres), centred on 0 (in `[-0.5, 0.5)`), faded out when the
/// footprint approaches the feature size.
pub fn noise(seed: u64, x: f64, y: f64, feature: f64, fp: f64) -> f32 {
    let k = detail(fp, feature);
    if k <= 0.0 {
        return 0.0;
    }
    (value_noise(seed, x / feature, y / feature) - 0.5) * k
}

/// Fractal noise with `octaves` octaves starting at `feature`, each halving; in about `[-0.5, 0.5]`.
pub fn fbm(seed: u64, x: f64, y: f64, feature: f64, octaves: u32, fp: f64) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut f = feature;
    let mut norm = 0.0;
    for o in 0..octaves {
        sum += amp * noise(seed.wrapping_add(o as u64 * 7919), x, y, f, fp);
        norm += amp;
        amp *= 0.5;
        f *= 0.5;
    }
    sum / norm
}

/// Integral over `(-inf, x]`-from-0 of the periodic indicator of `[0, width)` mod `period`.
fn pulse_integral(x: f64, period: f64, width: f64) -> f64 {
    let k = ffloor(x / period);
    k * width + (x - k * period).clamp(0.0, width)
}

/// Coverage in `[0, 1]` of the stripes `{x : (x - start) mod period in [0, width)}` over the box
/// `[x - fp/2, x + fp/2]` (exact box filter of the pulse train).
pub fn pulse(x: f64, period: f64, start: f64, width: f64, fp: f64) -> f32 {
    let x = x - start;
    if fp < 1e-9 {
        let r = x - ffloor(x / period) * period;
        return if r < width { 1.0 } else { 0.0 };
    }
    let h = fp * 0.5;
    ((pulse_integral(x + h, period, width) - pulse_integral(x - h, period, width)) / fp)
        .clamp(0.0, 1.0) as f32
}

/// Coverage of the interval `[a, b]` over the box `[x - fp/2, x + fp/2]`.
pub fn range(x: f64, a: f64, b: f64, fp: f64) -> f32 {
    if b <= a {
        return 0.0;
    }
    if fp < 1e-9 {
        return if x >= a && x < b { 1.0 } else { 0.0 };
    }
    let h = fp * 0.5;
    let lo = (x - h).max(a);
    let hi = (x + h).min(b);
    ((hi - lo).max(0.0) / fp) as f32
}

/// Coverage of a rectangular frame (outline of width `line`) of the cell `[a0,a1] x [b0,b1]`.
pub fn frame(u: f64, v: f64, a: (f64, f64), b: (f64, f64), line: f64, fp: f64) -> (f32, f32) {
    let outer = range(u, a.0, a.1, fp) * range(v, b.0, b.1, fp);
    let inner = range(u, a.0 + line, a.1 - line, fp) * range(v, b.0 + line, b.1 - line, fp);
    (outer, inner)
}

/// Index of the cell of `x` in a grid of `period` starting at `start`.
pub fn cell(x: f64, period: f64, start: f64) -> i64 {
    ffloor((x - start) / period) as i64
}

/// A colour from hue (turns), saturation and value.
pub fn hsv(h: f32, s: f32, v: f32) -> Rgb {
    let h = (h.rem_euclid(1.0)) * 6.0;
    let i = ffloor(h as f64) as f32;
    let f = h - i;
    let p = v * (1.0 - s);
    let q = v * (1.0 - s * f);
    let t = v * (1.0 - s * (1.0 - f));
    match i as i32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pulse_filter_is_exact_average() {
        // Stripes of width 0.25 in period 1: a footprint of a whole period averages to 0.25.
        for x in [0.0, 0.13, 0.5, 3.7] {
            assert!((pulse(x, 1.0, 0.0, 0.25, 1.0) - 0.25).abs() < 1e-6);
            assert!((pulse(x, 1.0, 0.0, 0.25, 7.0) - 0.25).abs() < 1e-6);
        }
        assert_eq!(pulse(0.1, 1.0, 0.0, 0.25, 0.0), 1.0);
        assert_eq!(pulse(0.3, 1.0, 0.0, 0.25, 0.0), 0.0);
        // Half-covered edge.
        assert!((pulse(0.25, 1.0, 0.0, 0.25, 0.1) - 0.5).abs() < 1e-6);
        assert!((range(1.0, 0.0, 1.0, 0.5) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn noise_is_bounded_and_deterministic() {
        for i in 0..100 {
            let v = value_noise(7, i as f64 * 0.37, i as f64 * 0.11);
            assert!((0.0..1.0).contains(&v));
            assert_eq!(v, value_noise(7, i as f64 * 0.37, i as f64 * 0.11));
        }
    }
}

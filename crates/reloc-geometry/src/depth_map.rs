//! The metric depth map: shared by the readers that load it (reloc-data), the depth stage that
//! fuses it (reloc-depth) and the synthesis that warps with it (reloc-synth). Pure.

/// A metric depth map, row-major; `0.0` marks an invalid pixel. Depth is along the optical axis.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    /// `[height * width]`, metres.
    pub depth_m: Vec<f32>,
}

impl DepthMap {
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            depth_m: vec![0.0; width as usize * height as usize],
        }
    }

    pub fn get(&self, x: u32, y: u32) -> f32 {
        self.depth_m[y as usize * self.width as usize + x as usize]
    }

    pub fn is_valid(&self, x: u32, y: u32) -> bool {
        let d = self.get(x, y);
        d.is_finite() && d > 0.0
    }

    /// Fraction of valid pixels.
    pub fn valid_fraction(&self) -> f64 {
        if self.depth_m.is_empty() {
            return 0.0;
        }
        self.depth_m
            .iter()
            .filter(|d| d.is_finite() && **d > 0.0)
            .count() as f64
            / self.depth_m.len() as f64
    }

    /// 16-bit values `round(depth / scale_m)`, `[height * width]`; invalid or out-of-range
    /// depths become 0 (the encoding of reloc's depth PNGs, docs/formats.md).
    pub fn to_u16_values(&self, scale_m: f64) -> Vec<u16> {
        self.depth_m
            .iter()
            .map(|d| {
                let v = (*d as f64 / scale_m).round();
                if d.is_finite() && *d > 0.0 && (1.0..65535.0).contains(&v) {
                    v as u16
                } else {
                    0
                }
            })
            .collect()
    }

    /// Nearest-neighbour resize (depth must not be interpolated across edges).
    pub fn resized_nearest(&self, width: u32, height: u32) -> Self {
        let mut out = Self::new(width, height);
        for y in 0..height {
            let sy = (((y as f64 + 0.5) * self.height as f64 / height as f64) as u32)
                .min(self.height - 1);
            for x in 0..width {
                let sx = (((x as f64 + 0.5) * self.width as f64 / width as f64) as u32)
                    .min(self.width - 1);
                out.depth_m[y as usize * width as usize + x as usize] = self.get(sx, sy);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_resize_and_validity_by_hand() {
        let mut d = DepthMap::new(2, 2);
        d.depth_m = vec![1.0, 0.0, f32::NAN, 70.0];
        assert!(d.is_valid(0, 0) && !d.is_valid(1, 0) && !d.is_valid(0, 1));
        assert!((d.valid_fraction() - 0.5).abs() < 1e-12);
        // 1 m at 1 mm per unit = 1000; 70 m is out of the 16-bit range: 0.
        assert_eq!(d.to_u16_values(0.001), vec![1000, 0, 0, 0]);
        let up = d.resized_nearest(4, 4);
        assert_eq!(up.get(0, 0), 1.0);
        assert_eq!(up.get(1, 1), 1.0);
        assert_eq!(up.get(3, 3), 70.0);
    }
}

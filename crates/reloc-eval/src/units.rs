//! Display units of translation errors, chosen by the scale of the scene.
//!
//! # Rule
//! The statistic is the **ground extent** of the ground-truth cameras: the diagonal of the
//! bounding box of their centres in the ground plane
//! ([`reloc_geometry::stats::ground_extent_m`]), the plane being orthogonal to the up vector
//! estimated from the same cameras ([`reloc_geometry::estimate_up`]). It is the statistic, and
//! [`Units::INDOOR_MAX_EXTENT_M`] = 20 m the threshold, of reloc-synth's
//! `ScenePreset::from_extent_m` (outdoor above 20 m): a scene of at most 20 m is indoor and its
//! errors are shown in **centimetres** (7-Scenes rooms span a few metres, errors are a few
//! centimetres; redkitchen seq-01 spans 2.1 m), a larger one outdoor and shown in **metres**
//! (the Cambridge test splits span 31 m, ShopFacade, to 470 m, Street).
//! Where the up vector cannot be estimated (no cameras, up directions cancelling) or the extent
//! is not finite, metres.
//!
//! Only the display changes: `results.json` and every `_m` field stay in metres.

use reloc_geometry::Pose;
use serde::{Deserialize, Serialize};

use crate::table::format_value;

/// The unit translation errors are displayed in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Units {
    /// Metres (`m`), outdoor scenes and the default.
    #[default]
    #[serde(rename = "m")]
    Metres,
    /// Centimetres (`cm`), indoor scenes.
    #[serde(rename = "cm")]
    Centimetres,
}

/// The ground extent of a set of camera poses ([module rule](self)): `None` when the up
/// vector cannot be estimated.
pub fn ground_extent_m(poses: &[Pose]) -> Option<f64> {
    let up = reloc_geometry::estimate_up(poses).ok()?.up_world;
    Some(reloc_geometry::stats::ground_extent_m(poses, &up))
}

impl Units {
    /// Scenes whose ground-truth cameras span at most this (ground extent, metres) are shown in
    /// centimetres; the same 20 m as reloc-synth's `ScenePreset::OUTDOOR_MIN_EXTENT_M`.
    pub const INDOOR_MAX_EXTENT_M: f64 = 20.0;

    /// The units of a scene whose cameras span `extent_m` (ground extent): centimetres up to
    /// and including [`Units::INDOOR_MAX_EXTENT_M`], metres above it and for a non-finite or
    /// negative extent.
    pub fn from_extent_m(extent_m: f64) -> Self {
        if extent_m.is_finite() && (0.0..=Self::INDOOR_MAX_EXTENT_M).contains(&extent_m) {
            Self::Centimetres
        } else {
            Self::Metres
        }
    }

    /// The units for a scene with these ground-truth poses ([module rule](self)).
    pub fn for_poses(poses: &[Pose]) -> Self {
        ground_extent_m(poses).map_or(Self::Metres, Self::from_extent_m)
    }

    /// `m`, `metre(s)`, `meter(s)` or `cm`, `centimetre(s)`, `centimeter(s)` (any case).
    pub fn parse(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "m" | "metre" | "metres" | "meter" | "meters" => Some(Self::Metres),
            "cm" | "centimetre" | "centimetres" | "centimeter" | "centimeters" => {
                Some(Self::Centimetres)
            }
            _ => None,
        }
    }

    /// The unit symbol: `m` or `cm`.
    pub fn symbol(self) -> &'static str {
        match self {
            Self::Metres => "m",
            Self::Centimetres => "cm",
        }
    }

    /// Display units per metre: 1 or 100.
    pub fn per_metre(self) -> f64 {
        match self {
            Self::Metres => 1.0,
            Self::Centimetres => 100.0,
        }
    }

    /// A translation of `metres` in these units.
    pub fn from_metres(self, metres: f64) -> f64 {
        metres * self.per_metre()
    }

    /// A translation of `metres` as a table number in these units ([`format_value`]:
    /// `0.44` m, `44.0` cm; `inf`, `nan` kept), without the symbol.
    pub fn format_translation(self, metres: f64) -> String {
        format_value(self.from_metres(metres))
    }

    /// A table cell `median translation / median rotation (°)` in these units: `0.44/5.61` in
    /// metres is `44.0/5.61` in centimetres.
    pub fn format_cell(self, translation_m: f64, rotation_deg: f64) -> String {
        format!(
            "{}/{}",
            self.format_translation(translation_m),
            format_value(rotation_deg)
        )
    }
}

impl std::fmt::Display for Units {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.symbol())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reloc_geometry::{UnitQuaternion, Vector3};

    /// Upright cameras (identity rotation: up is world -y, the ground plane x-z) at `xs`.
    fn line(xs: &[f64]) -> Vec<Pose> {
        xs.iter()
            .map(|x| Pose::new(UnitQuaternion::identity(), Vector3::new(*x, 1.5, 0.0)))
            .collect()
    }

    #[test]
    fn rule_by_ground_extent() {
        assert_eq!(Units::from_extent_m(0.0), Units::Centimetres);
        assert_eq!(Units::from_extent_m(3.1), Units::Centimetres);
        assert_eq!(Units::from_extent_m(20.0), Units::Centimetres);
        assert_eq!(Units::from_extent_m(20.001), Units::Metres);
        assert_eq!(Units::from_extent_m(283.5), Units::Metres);
        assert_eq!(Units::from_extent_m(f64::NAN), Units::Metres);
        assert_eq!(Units::from_extent_m(f64::INFINITY), Units::Metres);
        // 10 m along x, plus a camera 50 m above the others: height is not ground extent.
        let mut room = line(&[0.0, 4.0, 10.0]);
        room.push(Pose::new(
            UnitQuaternion::identity(),
            Vector3::new(5.0, -50.0, 0.0),
        ));
        assert!((ground_extent_m(&room).unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(Units::for_poses(&room), Units::Centimetres);
        // A 30 m x 40 m square: diagonal 50 m.
        let mut square = line(&[0.0, 30.0]);
        square.push(Pose::new(
            UnitQuaternion::identity(),
            Vector3::new(30.0, 1.5, 40.0),
        ));
        assert!((ground_extent_m(&square).unwrap() - 50.0).abs() < 1e-9);
        assert_eq!(Units::for_poses(&square), Units::Metres);
        assert_eq!(ground_extent_m(&[]), None);
        assert_eq!(Units::for_poses(&[]), Units::Metres);
    }

    #[test]
    fn formatting_and_names() {
        assert_eq!(Units::Metres.format_translation(0.44), "0.44");
        assert_eq!(Units::Centimetres.format_translation(0.44), "44.0");
        assert_eq!(Units::Centimetres.format_translation(0.0123), "1.23");
        assert_eq!(Units::Centimetres.format_translation(2.5), "250");
        assert_eq!(Units::Centimetres.format_translation(f64::INFINITY), "inf");
        assert_eq!(Units::Centimetres.format_translation(f64::NAN), "nan");
        assert_eq!(Units::Metres.format_cell(0.44, 5.61), "0.44/5.61");
        assert_eq!(Units::Centimetres.format_cell(0.44, 5.61), "44.0/5.61");
        assert_eq!(Units::Centimetres.format_cell(0.031, 1.2), "3.10/1.20");
        assert_eq!(Units::Centimetres.from_metres(0.05), 5.0);
        assert_eq!(
            (Units::Metres.symbol(), Units::Centimetres.to_string()),
            ("m", "cm".to_string())
        );
        assert_eq!(Units::parse("CM"), Some(Units::Centimetres));
        assert_eq!(Units::parse("metres"), Some(Units::Metres));
        assert_eq!(Units::parse("mm"), None);
        assert_eq!(Units::default(), Units::Metres);
        assert_eq!(
            serde_json::to_string(&Units::Centimetres).unwrap(),
            "\"cm\""
        );
    }
}

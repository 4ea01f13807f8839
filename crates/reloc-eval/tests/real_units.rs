//! The display-unit rule on the real scenes in `$RELOC_DATA` (default `../shared/data`): every
//! Cambridge test split is shown in metres, 7-Scenes in centimetres. Skips with a message when
//! the data is absent.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use reloc_data::Split;
use reloc_eval::read::read_poses;
use reloc_eval::units::ground_extent_m;
use reloc_eval::Units;

#[test]
fn cambridge_in_metres_seven_scenes_in_centimetres() {
    if reloc_testdata::data("", "real_units").is_none() {
        return;
    }
    let mut checked = 0;
    let scenes = [
        ("cambridge/KingsCollege", Some(Split::Test), Units::Metres),
        ("cambridge/OldHospital", Some(Split::Test), Units::Metres),
        ("cambridge/ShopFacade", Some(Split::Test), Units::Metres),
        ("cambridge/StMarysChurch", Some(Split::Test), Units::Metres),
        ("cambridge/Street", Some(Split::Test), Units::Metres),
        ("cambridge/GreatCourt", Some(Split::Test), Units::Metres),
        ("7scenes/redkitchen", None, Units::Centimetres),
        (
            "7scenes/stairs-sample",
            Some(Split::Test),
            Units::Centimetres,
        ),
    ];
    for (scene, split, want) in scenes {
        let Some(dir) = reloc_testdata::data(scene, "real_units") else {
            continue;
        };
        let set = read_poses(&dir, None, split).unwrap_or_else(|e| panic!("{scene}: {e}"));
        let poses: Vec<_> = set.entries.iter().map(|e| e.pose).collect();
        let extent = ground_extent_m(&poses).unwrap();
        eprintln!(
            "{scene}: {} poses, ground extent {extent:.1} m -> {}",
            poses.len(),
            Units::for_poses(&poses)
        );
        assert_eq!(Units::for_poses(&poses), want, "{scene}: extent {extent} m");
        checked += 1;
    }
    eprintln!("{checked} scenes checked");
}

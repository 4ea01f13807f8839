//! COLMAP binary files. The first byte picks cameras / images / points3D; whatever parses must
//! encode back to exactly the input bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use reloc_data::colmap::*;

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    match which % 3 {
        0 => {
            if let Ok(c) = parse_cameras_bin(rest, "cameras.bin") {
                assert_eq!(encode_cameras_bin(&c), rest);
            }
        }
        1 => {
            if let Ok(i) = parse_images_bin(rest, "images.bin") {
                assert_eq!(encode_images_bin(&i), rest);
                for im in &i {
                    assert!(im.pose().is_ok());
                }
            }
        }
        _ => {
            if let Ok(p) = parse_points3d_bin(rest, "points3D.bin") {
                assert_eq!(encode_points3d_bin(&p), rest);
            }
        }
    }
});

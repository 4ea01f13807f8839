//! COLMAP text files. The first byte picks cameras / images / points3D; whatever parses must
//! survive format -> parse unchanged.
#![no_main]

use libfuzzer_sys::fuzz_target;
use reloc_data::colmap::*;

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    let text = String::from_utf8_lossy(rest);
    match which % 3 {
        0 => {
            if let Ok(c) = parse_cameras_txt(&text, "cameras.txt") {
                let back = parse_cameras_txt(&format_cameras_txt(&c), "again");
                assert_eq!(back.ok().as_ref(), Some(&c));
                for cam in &c {
                    let _ = cam.to_pinhole();
                    let _ = cam.distortion();
                }
            }
        }
        1 => {
            if let Ok(i) = parse_images_txt(&text, "images.txt") {
                let back = parse_images_txt(&format_images_txt(&i), "again");
                assert_eq!(back.ok().as_ref(), Some(&i));
                for im in &i {
                    assert!(im.pose().is_ok());
                }
            }
        }
        _ => {
            if let Ok(p) = parse_points3d_txt(&text, "points3D.txt") {
                let back = parse_points3d_txt(&format_points3d_txt(&p), "again");
                assert_eq!(back.ok().as_ref(), Some(&p));
            }
        }
    }
});

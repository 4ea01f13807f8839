//! 7-Scenes `frame-NNNNNN.pose.txt` (4x4 camera-to-world matrices).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = reloc_data::sevenscenes::parse_pose(&text, "frame-000000.pose.txt");
});

//! COLMAP dense depth maps: parse, and whatever parses survives encode -> parse unchanged.
#![no_main]

use libfuzzer_sys::fuzz_target;
use reloc_data::colmap::{encode_depth_map, parse_depth_map};

fuzz_target!(|data: &[u8]| {
    if let Ok(d) = parse_depth_map(data, "fuzz.geometric.bin") {
        assert_eq!(d.depth_m.len(), d.width as usize * d.height as usize);
        assert!(d.depth_m.iter().all(|v| v.is_finite() && *v >= 0.0));
        let again = parse_depth_map(&encode_depth_map(&d), "again");
        assert_eq!(again.ok().as_ref(), Some(&d));
    }
});

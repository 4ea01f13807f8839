//! kapture text files: the input is split at `\x1e` (record separator) into sensors.txt,
//! rigs.txt, trajectories.txt and records_camera.txt, parsed as `reloc_data::kapture` reads a
//! `sensors/` folder. No panic; a posed record count never exceeds the records.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let mut parts = text.split('\u{1e}');
    let (s, r, t, c) = (
        parts.next().unwrap_or(""),
        parts.next().unwrap_or(""),
        parts.next().unwrap_or(""),
        parts.next().unwrap_or(""),
    );
    if let Ok(n) = reloc_data::kapture::parse_texts(s, r, t, c) {
        assert!(n <= c.lines().count());
    }
});

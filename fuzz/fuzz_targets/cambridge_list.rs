//! Cambridge Landmarks pose lists (`dataset_train.txt`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = reloc_data::cambridge::parse_list(&text, "dataset_train.txt", reloc_data::Split::Train);
});

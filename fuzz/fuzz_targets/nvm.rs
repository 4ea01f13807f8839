//! NVM_V3 text: the parser must return a model or an error, never panic or allocate by a count.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(model) = reloc_data::nvm::parse_nvm(&text, "fuzz.nvm") {
        // Every measurement refers to a camera of the model.
        for p in &model.points {
            for m in &p.measurements {
                assert!(m.image_index < model.cameras.len());
            }
        }
    }
});

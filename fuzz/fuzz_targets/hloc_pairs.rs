//! hloc retrieval pairs (`query db` per line): whatever parses survives format -> parse.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(pairs) = reloc_data::pairs::parse_pairs(&text, "pairs.txt") {
        let lists: Vec<(String, Vec<String>)> = pairs
            .iter()
            .map(|(q, db, _)| (q.clone(), vec![db.clone()]))
            .collect();
        let back = reloc_data::pairs::parse_pairs(&reloc_data::pairs::format_pairs(&lists), "again")
            .expect("formatted pairs parse");
        let names = |p: &[reloc_data::pairs::Pair]| -> Vec<(String, String)> {
            p.iter().map(|(q, d, _)| (q.clone(), d.clone())).collect()
        };
        assert_eq!(names(&back), names(&pairs));
    }
});

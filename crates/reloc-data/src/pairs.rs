//! hloc's retrieval pairs (`pairs_from_retrieval`, `pairs-query-netvlad20.txt`): one `query db`
//! pair per line, whitespace-separated image names, best first for each query. reloc reads them
//! as the NN lists of `reloc localize --pairs` and writes them from `reloc index query --pairs`.

use std::path::Path;

use crate::DataError;

/// One pair: `(query name, map image name, line)`.
pub type Pair = (String, String, usize);

/// The pairs of `text` (from `source`, for messages): blank lines and `#` comments skipped; a
/// line that is not two names is an error naming the line.
pub fn parse_pairs(text: &str, source: &str) -> Result<Vec<Pair>, DataError> {
    let mut out = Vec::new();
    for (i, line) in crate::text::strip_bom(text).lines().enumerate() {
        let line_no = i + 1;
        // A byte-order mark is noise (a concatenation of files): read as a space, so that no
        // name holds one.
        let cleaned = line.replace('\u{feff}', " ");
        let l = cleaned.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let mut words = l.split_whitespace();
        let (Some(q), Some(db), None) = (words.next(), words.next(), words.next()) else {
            return Err(DataError::parse(
                source,
                line_no,
                "pair",
                format!("`{l}`: expected two image names, `query db`"),
            ));
        };
        out.push((q.to_string(), db.to_string(), line_no));
    }
    Ok(out)
}

/// The pairs file at `path` ([`parse_pairs`]).
pub fn read_pairs(path: &Path) -> Result<Vec<Pair>, DataError> {
    parse_pairs(&crate::text::read_text(path)?, &path.display().to_string())
}

/// For each query name, the indices in `map` of its pairs' map images, in the file's order;
/// an error names the first query without a pair and the first map image not in the map.
pub fn nn_lists(
    pairs: &[Pair],
    queries: &[&str],
    map: &[&str],
    source: &str,
) -> Result<Vec<Vec<usize>>, DataError> {
    let index: std::collections::HashMap<&str, usize> =
        map.iter().enumerate().map(|(i, n)| (*n, i)).collect();
    let mut by_query: std::collections::HashMap<&str, Vec<usize>> = Default::default();
    for (q, db, line) in pairs {
        let Some(&j) = index.get(db.as_str()) else {
            return Err(DataError::parse(
                source,
                *line,
                "db",
                format!("`{db}` is not a map (training) image of the dataset"),
            ));
        };
        by_query.entry(q.as_str()).or_default().push(j);
    }
    queries
        .iter()
        .map(|q| {
            by_query.remove(q).ok_or_else(|| DataError::Invalid {
                file: source.to_string(),
                message: format!("no pair for the query `{q}`"),
            })
        })
        .collect()
}

/// `query db` lines, best first for each query.
pub fn format_pairs(lists: &[(String, Vec<String>)]) -> String {
    let mut s = String::new();
    for (q, dbs) in lists {
        for db in dbs {
            s.push_str(&format!("{q} {db}\n"));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_read_into_nn_lists() {
        let text = "# netvlad\nq1.png m2.png\nq1.png  m0.png\n\nq2.png\tm1.png\n";
        let pairs = parse_pairs(text, "p.txt").unwrap();
        assert_eq!(pairs.len(), 3);
        let lists = nn_lists(
            &pairs,
            &["q2.png", "q1.png"],
            &["m0.png", "m1.png", "m2.png"],
            "p.txt",
        )
        .unwrap();
        assert_eq!(lists, vec![vec![1], vec![2, 0]]);
        let back = format_pairs(&[("q1.png".into(), vec!["m2.png".into(), "m0.png".into()])]);
        assert_eq!(back, "q1.png m2.png\nq1.png m0.png\n");
        let e = parse_pairs("q1.png m1.png extra\n", "p.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.txt:1: field `pair`"), "{e}");
        let e = nn_lists(&pairs, &["q1.png"], &["m0.png"], "p.txt")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("p.txt:2: field `db`") && e.contains("m2.png"),
            "{e}"
        );
        let e = nn_lists(&pairs[..1], &["q3.png"], &["m2.png"], "p.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no pair for the query `q3.png`"), "{e}");
    }
}

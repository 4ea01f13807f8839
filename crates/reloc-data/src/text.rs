//! Small helpers shared by the text parsers, and the one text-file reader of reloc.
//!
//! Every text file reloc reads (pose lists, hloc results, 7-Scenes pose/split/intrinsics files,
//! NVM, COLMAP `.txt`, `dataset.json`, `depth.json`, prediction files) goes through
//! [`read_text_file`] or [`decode_text`]: the bytes must be UTF-8 (the error gives the byte
//! offset of the first invalid byte) and hold no NUL byte, and a leading UTF-8 byte-order mark
//! is removed. Parsers that take a `&str` remove a leading byte-order mark too ([`strip_bom`]),
//! and all of them read CRLF line ends like LF.

use serde::{Deserialize, Serialize};

use crate::DataError;

/// The UTF-8 byte-order mark as a character (U+FEFF).
pub const BOM: char = '\u{feff}';

/// `text` without a leading byte-order mark (U+FEFF), which some Windows editors write.
pub fn strip_bom(text: &str) -> &str {
    text.strip_prefix(BOM).unwrap_or(text)
}

/// Check that `bytes` are UTF-8 text and return it without a leading byte-order mark.
///
/// Errors ([`DataError::Binary`], naming `source` and the byte offset): the first byte that is
/// not valid UTF-8 (with a hint when the file starts with a UTF-16 byte-order mark), or the
/// first NUL byte (no text format of reloc holds one: a binary file).
pub fn decode_text(bytes: Vec<u8>, source: &str) -> Result<String, DataError> {
    let binary = |offset: usize, message: String| DataError::Binary {
        file: source.to_string(),
        offset: offset as u64,
        field: "text".into(),
        message,
    };
    let text = match String::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let bytes = e.as_bytes();
            let at = e.utf8_error().valid_up_to();
            let byte = bytes.get(at).copied().unwrap_or(0);
            let hint = if bytes.starts_with(&[0xff, 0xfe]) || bytes.starts_with(&[0xfe, 0xff]) {
                ": the file starts with a UTF-16 byte-order mark; save it as UTF-8"
            } else {
                ": not a text file (binary?)"
            };
            return Err(binary(
                at,
                format!("byte 0x{byte:02x} is not valid UTF-8{hint}"),
            ));
        }
    };
    if let Some(at) = text.bytes().position(|b| b == 0) {
        return Err(binary(
            at,
            "NUL byte: a binary file, not a text file".to_string(),
        ));
    }
    Ok(match text.strip_prefix(BOM) {
        Some(rest) => rest.to_string(),
        None => text,
    })
}

/// Read a whole file as UTF-8 text ([`decode_text`]: strict UTF-8, no NUL byte, a leading
/// byte-order mark removed), mapping I/O errors to [`DataError::Io`].
pub fn read_text_file(path: &std::path::Path) -> Result<String, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    decode_text(bytes, &path.display().to_string())
}

/// Rows of a table whose lines had `extra` more fields than the format has, all of them
/// numbers, which the reader ignored (e.g. the focal length that published pseudo-ground-truth
/// Cambridge lists add as a 9th field).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExtraColumns {
    /// How many fields beyond the format's.
    pub extra: usize,
    /// How many rows had exactly that many.
    pub rows: usize,
    /// The 1-based line of the first such row.
    pub first_line: usize,
}

impl ExtraColumns {
    /// Count one row of `extra` extra fields on `line` into `tally` (one entry per distinct
    /// `extra`, in the order first seen).
    pub fn count(tally: &mut Vec<ExtraColumns>, extra: usize, line: usize) {
        match tally.iter_mut().find(|e| e.extra == extra) {
            Some(e) => e.rows += 1,
            None => tally.push(ExtraColumns {
                extra,
                rows: 1,
                first_line: line,
            }),
        }
    }

    /// The warning for this tally: `f.txt: 3 rows have 1 extra numeric column after
    /// `name X Y Z W P Q R` (first on line 4); ignored`.
    pub fn warning(&self, source: &str, row_layout: &str) -> String {
        let (rows, have) = if self.rows == 1 {
            ("1 row".to_string(), "has")
        } else {
            (format!("{} rows", self.rows), "have")
        };
        let columns = if self.extra == 1 { "column" } else { "columns" };
        format!(
            "{source}: {rows} {have} {} extra numeric {columns} after `{row_layout}` (first on line {}); ignored",
            self.extra, self.first_line
        )
    }
}

/// Check the fields of a row beyond the first `expected`: each must be a number (they are
/// ignored). Returns how many there are; an error names the line and the field by its 1-based
/// position (`f.txt:4: field `9`: ...`).
pub fn check_extra_fields(
    source: &str,
    line: usize,
    tokens: &[&str],
    expected: usize,
    row_layout: &str,
) -> Result<usize, DataError> {
    let extra = tokens.get(expected..).unwrap_or(&[]);
    for (k, t) in extra.iter().enumerate() {
        if t.parse::<f64>().is_err() {
            return Err(DataError::parse(
                source,
                line,
                (expected + k + 1).to_string(),
                format!(
                    "`{t}` is not a number: a row is `{row_layout}`, and extra trailing fields \
                     are accepted (and ignored) only when they are numbers"
                ),
            ));
        }
    }
    Ok(extra.len())
}

/// Shortest text that reads back as the same `f64` (plain decimals for magnitudes in
/// `[1e-5, 1e16)` and zero, exponent notation otherwise, so tiny values stay short).
pub(crate) fn fmt_f64(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || (1e-5..1e16).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Parse one whitespace-separated field as a finite `f64`.
pub(crate) fn parse_f64(
    file: &str,
    line: usize,
    field: &str,
    token: Option<&str>,
) -> Result<f64, DataError> {
    let token = token.ok_or_else(|| DataError::parse(file, line, field, "missing"))?;
    let v: f64 = token
        .parse()
        .map_err(|_| DataError::parse(file, line, field, format!("`{token}` is not a number")))?;
    if !v.is_finite() {
        return Err(DataError::parse(
            file,
            line,
            field,
            format!("`{token}` is not finite"),
        ));
    }
    Ok(v)
}

/// Parse one whitespace-separated field as an integer type.
pub(crate) fn parse_int<T: std::str::FromStr>(
    file: &str,
    line: usize,
    field: &str,
    token: Option<&str>,
) -> Result<T, DataError> {
    let token = token.ok_or_else(|| DataError::parse(file, line, field, "missing"))?;
    token.parse().map_err(|_| {
        DataError::parse(
            file,
            line,
            field,
            format!("`{token}` is not a valid integer"),
        )
    })
}

/// The crate's name for [`read_text_file`].
pub(crate) fn read_text(path: &std::path::Path) -> Result<String, DataError> {
    read_text_file(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_strips_bom_and_keeps_crlf_text() {
        let text = decode_text(b"\xef\xbb\xbfa 1\r\nb 2\r\n".to_vec(), "f.txt").unwrap();
        assert_eq!(text, "a 1\r\nb 2\r\n");
        assert_eq!(text.lines().collect::<Vec<_>>(), vec!["a 1", "b 2"]);
        assert_eq!(strip_bom("\u{feff}x"), "x");
        assert_eq!(strip_bom("x\u{feff}"), "x\u{feff}");
        assert_eq!(decode_text(Vec::new(), "f.txt").unwrap(), "");
    }

    #[test]
    fn non_utf8_names_the_byte_offset_once() {
        // `é` in Latin-1 (0xe9) after 11 valid bytes.
        let err = decode_text(b"a.png 1\ncaf\xe9 2\n".to_vec(), "f.txt").unwrap_err();
        assert_eq!(
            err.to_string(),
            "f.txt: byte offset 11: field `text`: byte 0xe9 is not valid UTF-8: not a text \
             file (binary?)"
        );
        let err = decode_text(b"\xff\xfea\x00".to_vec(), "u16.txt")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "u16.txt: byte offset 0: field `text`: byte 0xff is not valid UTF-8: the file \
             starts with a UTF-16 byte-order mark; save it as UTF-8"
        );
        let err = decode_text(b"abc\x00def".to_vec(), "b.bin")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "b.bin: byte offset 3: field `text`: NUL byte: a binary file, not a text file"
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.txt");
        std::fs::write(&p, b"\xef\xbb\xbfok\r\n").unwrap();
        assert_eq!(read_text_file(&p).unwrap(), "ok\r\n");
        std::fs::write(&p, b"ok\n\x80").unwrap();
        match read_text_file(&p) {
            Err(DataError::Binary { offset, file, .. }) => {
                assert_eq!(offset, 3);
                assert_eq!(file, p.display().to_string());
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn extra_columns_tally_and_messages() {
        let mut tally = Vec::new();
        ExtraColumns::count(&mut tally, 1, 4);
        ExtraColumns::count(&mut tally, 1, 5);
        ExtraColumns::count(&mut tally, 2, 9);
        assert_eq!(
            tally,
            vec![
                ExtraColumns {
                    extra: 1,
                    rows: 2,
                    first_line: 4
                },
                ExtraColumns {
                    extra: 2,
                    rows: 1,
                    first_line: 9
                }
            ]
        );
        assert_eq!(
            tally[0].warning("f.txt", "n X"),
            "f.txt: 2 rows have 1 extra numeric column after `n X` (first on line 4); ignored"
        );
        assert_eq!(
            tally[1].warning("f.txt", "n X"),
            "f.txt: 1 row has 2 extra numeric columns after `n X` (first on line 9); ignored"
        );
        let tokens = ["a", "1", "2", "3.5", "-4e2"];
        assert_eq!(check_extra_fields("f", 1, &tokens, 3, "n X Y").unwrap(), 2);
        assert_eq!(
            check_extra_fields("f", 1, &tokens[..3], 3, "n X Y").unwrap(),
            0
        );
        let err = check_extra_fields("f", 7, &["a", "1", "2", "x"], 3, "n X Y")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "f:7: field `4`: `x` is not a number: a row is `n X Y`, and extra trailing \
             fields are accepted (and ignored) only when they are numbers"
        );
    }
}

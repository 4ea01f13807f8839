//! Small helpers shared by the text parsers.

use crate::DataError;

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

/// Read a whole file as UTF-8 text (lossy), mapping I/O errors to [`DataError::Io`].
pub(crate) fn read_text(path: &std::path::Path) -> Result<String, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

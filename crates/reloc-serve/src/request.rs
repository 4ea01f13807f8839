//! What a localisation request holds, read and checked before any work is queued: the image
//! (JPEG or PNG; its size read from the header before the pixels, so that a decompression bomb
//! is refused unopened) and the intrinsics (`fx, fy, cx, cy`, or a COLMAP camera line). Every
//! refusal names the field and says why. Pure: bytes in, values out.

use std::collections::HashMap;
use std::io::Cursor;

use image::{ImageFormat, ImageReader, RgbImage};
use reloc_geometry::PinholeCamera;
use serde::Deserialize;

/// A request refused: the HTTP status, a short machine-readable code, the field at fault and a
/// message for a person.
#[derive(Clone, Debug, PartialEq)]
pub struct Refusal {
    pub status: u16,
    pub code: &'static str,
    pub field: Option<String>,
    pub message: String,
}

impl Refusal {
    pub fn new(status: u16, code: &'static str, field: Option<&str>, message: String) -> Self {
        Self {
            status,
            code,
            field: field.map(str::to_string),
            message,
        }
    }

    fn bad(field: &str, message: impl Into<String>) -> Self {
        Self::new(400, "bad_request", Some(field), message.into())
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{field}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

/// Limits on a query image.
#[derive(Clone, Copy, Debug)]
pub struct ImageLimits {
    pub max_pixels: u64,
    pub min_side: u32,
}

/// The largest ratio of an image's long side to its short side: a 16 x 2,500,000 image is
/// within any pixel limit, but resized to the working short side it would take gigabytes.
pub const MAX_ASPECT: u32 = 10;

/// The memory the decoder may take for the header (metadata chunks such as a PNG's
/// compressed ICC profile are inflated while it is read).
const HEADER_MAX_ALLOC: u64 = 16 << 20;

/// The format and size of an image, read from its header (no pixel decoded).
pub fn image_header(bytes: &[u8], limits: ImageLimits) -> Result<(ImageFormat, u32, u32), Refusal> {
    let format = image::guess_format(bytes).map_err(|_| {
        Refusal::bad(
            "image",
            format!(
                "not a JPEG or PNG image ({} bytes{})",
                bytes.len(),
                if bytes.is_empty() { ", empty" } else { "" }
            ),
        )
    })?;
    if !matches!(format, ImageFormat::Jpeg | ImageFormat::Png) {
        return Err(Refusal::bad(
            "image",
            format!("{format:?} images are not accepted; send JPEG or PNG"),
        ));
    }
    // The JPEG decoder fills a truncated scan with grey rather than failing: a JPEG must end
    // its last scan with the end-of-image marker.
    if format == ImageFormat::Jpeg && !jpeg_complete(bytes) {
        return Err(Refusal::bad(
            "image",
            format!(
                "the JPEG data ({} bytes) ends before its end-of-image marker: truncated",
                bytes.len()
            ),
        ));
    }
    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    let mut l = image::Limits::default();
    l.max_alloc = Some(HEADER_MAX_ALLOC);
    reader.limits(l);
    let (w, h) = reader.into_dimensions().map_err(|e| {
        Refusal::bad(
            "image",
            format!("its {format:?} header cannot be read: {e}"),
        )
    })?;
    let pixels = u64::from(w) * u64::from(h);
    if pixels > limits.max_pixels {
        return Err(Refusal::new(
            413,
            "image_too_large",
            Some("image"),
            format!(
                "{w}x{h} pixels ({pixels}) is over the limit of {} pixels; it was not decoded",
                limits.max_pixels
            ),
        ));
    }
    let (long, short) = (w.max(h), w.min(h));
    if short >= limits.min_side && long / short.max(1) > MAX_ASPECT {
        return Err(Refusal::bad(
            "image",
            format!("{w}x{h} pixels: a side more than {MAX_ASPECT} times the other"),
        ));
    }
    if w < limits.min_side || h < limits.min_side {
        return Err(Refusal::bad(
            "image",
            format!(
                "{w}x{h} pixels is too small to localise (at least {0}x{0})",
                limits.min_side
            ),
        ));
    }
    Ok((format, w, h))
}

/// Whether a JPEG's last scan (after its last start-of-scan marker, `FF DA`) is followed by
/// the end-of-image marker `FF D9`. Inside a scan a data byte `FF` is always followed by `00`
/// (or a restart marker), so neither marker appears there by chance.
fn jpeg_complete(bytes: &[u8]) -> bool {
    match bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]) {
        Some(i) => bytes[i..].windows(2).any(|w| w == [0xFF, 0xD9]),
        None => false,
    }
}

/// The image's pixels as RGB (after [`image_header`] accepted it), decoded with the pixel
/// limit as the decoder's own allocation limit too.
pub fn decode_image(
    bytes: &[u8],
    format: ImageFormat,
    limits: ImageLimits,
) -> Result<RgbImage, Refusal> {
    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    let mut l = image::Limits::default();
    // 8 bytes a pixel: 16-bit RGBA within the pixel limit decodes.
    l.max_alloc = Some(limits.max_pixels.saturating_mul(8));
    reader.limits(l);
    let img = reader.decode().map_err(|e| match e {
        image::ImageError::Limits(e) => Refusal::new(
            413,
            "image_too_large",
            Some("image"),
            format!("decoding it would take more memory than allowed: {e}"),
        ),
        e => Refusal::bad(
            "image",
            format!("the {format:?} data cannot be decoded: {e}"),
        ),
    })?;
    Ok(img.to_rgb8())
}

/// Intrinsics as sent in JSON: the four numbers, or a COLMAP camera line.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsJson {
    pub fx: Option<serde_json::Value>,
    pub fy: Option<serde_json::Value>,
    pub cx: Option<serde_json::Value>,
    pub cy: Option<serde_json::Value>,
    /// `MODEL WIDTH HEIGHT PARAMS…` or `CAMERA_ID MODEL WIDTH HEIGHT PARAMS…` (COLMAP's
    /// `cameras.txt`, its principal point in COLMAP's convention).
    pub camera: Option<String>,
    /// The query's name in the answer and the logs.
    pub name: Option<String>,
}

/// The intrinsics of a query (reloc's and OpenCV's convention: the centre of the top-left
/// pixel is (0, 0); a COLMAP line's principal point is converted), checked against the image
/// size `(w, h)`; and the query's name if the request gives one.
#[derive(Clone, Debug, PartialEq)]
pub struct Intrinsics {
    pub camera: PinholeCamera,
    pub name: Option<String>,
}

/// The URL's query parameters as a map; a parameter given twice is refused (which one would
/// count?).
pub fn unique_params(pairs: Vec<(String, String)>) -> Result<HashMap<String, String>, Refusal> {
    let mut out = HashMap::with_capacity(pairs.len());
    for (k, v) in pairs {
        if out.contains_key(&k) {
            return Err(Refusal::bad(
                "query",
                format!("the parameter {:?} is given twice", clip(&k)),
            ));
        }
        out.insert(k, v);
    }
    Ok(out)
}

/// Intrinsics from the URL's query parameters (`fx`, `fy`, `cx`, `cy` or `camera`, and `name`).
pub fn intrinsics_from_params(
    params: &HashMap<String, String>,
    size: (u32, u32),
) -> Result<Option<Intrinsics>, Refusal> {
    let keys = ["fx", "fy", "cx", "cy", "camera", "name"];
    if let Some(k) = params.keys().find(|k| !keys.contains(&k.as_str())) {
        return Err(Refusal::bad(
            "query",
            format!(
                "unknown parameter {:?}; expected {}",
                clip(k),
                keys.join(", ")
            ),
        ));
    }
    if !["fx", "fy", "cx", "cy", "camera"]
        .iter()
        .any(|k| params.contains_key(*k))
    {
        return Ok(None);
    }
    let number = |k: &str| -> Result<Option<f64>, Refusal> {
        match params.get(k) {
            None => Ok(None),
            Some(v) => v
                .trim()
                .parse::<f64>()
                .map(Some)
                .map_err(|_| Refusal::bad(k, format!("{:?} is not a number", clip(v)))),
        }
    };
    let values = [number("fx")?, number("fy")?, number("cx")?, number("cy")?];
    build(values, params.get("camera").map(String::as_str), size).map(|camera| {
        Some(Intrinsics {
            camera,
            name: params.get("name").cloned(),
        })
    })
}

/// Intrinsics from a JSON document ([`IntrinsicsJson`]).
pub fn intrinsics_from_json(text: &[u8], size: (u32, u32)) -> Result<Intrinsics, Refusal> {
    let j: IntrinsicsJson = serde_json::from_slice(text)
        .map_err(|e| Refusal::bad("intrinsics", format!("not the expected JSON: {e}")))?;
    let number = |k: &str, v: &Option<serde_json::Value>| -> Result<Option<f64>, Refusal> {
        match v {
            None => Ok(None),
            Some(serde_json::Value::Number(n)) => n
                .as_f64()
                .map(Some)
                .ok_or_else(|| Refusal::bad(k, format!("{n} is not a number"))),
            Some(other) => Err(Refusal::bad(k, format!("{other} is not a number"))),
        }
    };
    let values = [
        number("fx", &j.fx)?,
        number("fy", &j.fy)?,
        number("cx", &j.cx)?,
        number("cy", &j.cy)?,
    ];
    let camera = build(values, j.camera.as_deref(), size)?;
    Ok(Intrinsics {
        camera,
        name: j.name,
    })
}

/// The camera of the four numbers or of the COLMAP line (one of the two), for an image of
/// `size`.
fn build(
    values: [Option<f64>; 4],
    line: Option<&str>,
    (w, h): (u32, u32),
) -> Result<PinholeCamera, Refusal> {
    const NAMES: [&str; 4] = ["fx", "fy", "cx", "cy"];
    if let Some(line) = line {
        if let Some(i) = values.iter().position(Option::is_some) {
            return Err(Refusal::bad(
                NAMES[i],
                "give either fx, fy, cx, cy or a camera line, not both",
            ));
        }
        return colmap_line(line, (w, h));
    }
    let mut v = [0.0; 4];
    for (i, x) in values.iter().enumerate() {
        v[i] = x.ok_or_else(|| {
            Refusal::bad(
                NAMES[i],
                "missing (give fx, fy, cx, cy in pixels, or a COLMAP camera line)",
            )
        })?;
        if !v[i].is_finite() {
            return Err(Refusal::bad(
                NAMES[i],
                format!("{} is not a finite number", v[i]),
            ));
        }
    }
    for i in 0..2 {
        if v[i] <= 0.0 {
            return Err(Refusal::bad(
                NAMES[i],
                format!("the focal length must be positive (got {})", v[i]),
            ));
        }
    }
    PinholeCamera::new(w, h, v[0], v[1], v[2], v[3])
        .map_err(|e| Refusal::bad("intrinsics", e.to_string()))
}

/// A COLMAP camera line (with or without its id) for an image of `size`: a pinhole-like model
/// whose width and height are the image's.
fn colmap_line(line: &str, (w, h): (u32, u32)) -> Result<PinholeCamera, Refusal> {
    let tokens: Vec<&str> = line.split_whitespace().collect();
    let text = match tokens.first() {
        Some(t) if t.parse::<u32>().is_ok() => line.to_string(),
        Some(_) => format!("1 {line}"),
        None => return Err(Refusal::bad("camera", "empty camera line")),
    };
    let cams = reloc_data::colmap::parse_cameras_txt(&text, "camera")
        .map_err(|e| Refusal::bad("camera", e.to_string()))?;
    let cam = cams
        .first()
        .ok_or_else(|| Refusal::bad("camera", "empty camera line"))?;
    if (cam.width, cam.height) != (u64::from(w), u64::from(h)) {
        return Err(Refusal::bad(
            "camera",
            format!(
                "the camera is {}x{} but the image is {w}x{h}",
                cam.width, cam.height
            ),
        ));
    }
    if !cam.distortion().iter().all(|d| *d == 0.0) {
        return Err(Refusal::bad(
            "camera",
            format!(
                "{} has distortion {:?}; send an undistorted image with PINHOLE or SIMPLE_PINHOLE",
                cam.model.name(),
                cam.distortion()
            ),
        ));
    }
    cam.to_pinhole()
        .map_err(|e| Refusal::bad("camera", e.to_string()))
}

/// At most 40 characters of `s` (for messages that quote the client).
fn clip(s: &str) -> String {
    s.chars().take(40).collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const LIMITS: ImageLimits = ImageLimits {
        max_pixels: 1_000_000,
        min_side: 16,
    };

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let mut out = Vec::new();
        img.write_to(&mut Cursor::new(&mut out), ImageFormat::Png)
            .unwrap();
        out
    }

    fn params(kv: &[(&str, &str)]) -> HashMap<String, String> {
        kv.iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn a_png_is_read_from_its_header_then_decoded() {
        let bytes = png(40, 30);
        let (f, w, h) = image_header(&bytes, LIMITS).unwrap();
        assert_eq!((f, w, h), (ImageFormat::Png, 40, 30));
        let img = decode_image(&bytes, f, LIMITS).unwrap();
        assert_eq!(img.get_pixel(3, 2).0, [3, 2, 7]);
    }

    #[test]
    fn a_huge_header_is_refused_before_decoding() {
        // A PNG whose IHDR says 30000 x 30000: the header alone, no pixel data.
        let mut bytes = png(20, 20);
        bytes[16..20].copy_from_slice(&30000u32.to_be_bytes());
        bytes[20..24].copy_from_slice(&30000u32.to_be_bytes());
        let e = image_header(&bytes, LIMITS).unwrap_err();
        // The IHDR's CRC no longer matches: the decoder may refuse the header as corrupt (400)
        // or read the size and refuse it as too large (413); never decodes.
        assert!(e.status == 413 || e.status == 400, "{e:?}");
    }

    #[test]
    fn small_truncated_and_foreign_images_are_refused_naming_the_image() {
        let e = image_header(&png(1, 1), LIMITS).unwrap_err();
        assert_eq!((e.status, e.field.as_deref()), (400, Some("image")));
        assert!(e.message.contains("1x1"), "{e}");
        let e = image_header(b"GIF89a......", LIMITS).unwrap_err();
        assert!(e.message.contains("Gif"), "{e}");
        let e = image_header(&[0u8; 64], LIMITS).unwrap_err();
        assert!(e.message.contains("not a JPEG or PNG"), "{e}");
        let bytes = png(40, 30);
        let cut = &bytes[..bytes.len() - 30];
        let (f, _, _) = image_header(cut, LIMITS).unwrap();
        let e = decode_image(cut, f, LIMITS).unwrap_err();
        assert!(e.message.contains("cannot be decoded"), "{e}");
    }

    #[test]
    fn a_jpeg_cut_short_is_refused_whole_it_decodes() {
        let img = RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8 * 4, y as u8 * 5, 9]));
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode_image(&img)
            .unwrap();
        let (f, _, _) = image_header(&jpeg, LIMITS).unwrap();
        assert_eq!(
            decode_image(&jpeg, f, LIMITS).unwrap().dimensions(),
            (64, 48)
        );
        let e = image_header(&jpeg[..jpeg.len() * 2 / 3], LIMITS).unwrap_err();
        assert!(e.message.contains("truncated"), "{e}");
        assert!(!jpeg_complete(&[0xFF, 0xD8, 0xFF, 0xD9]), "no scan at all");
    }

    #[test]
    fn a_sliver_and_a_repeated_parameter_are_refused() {
        let e = image_header(&png(16, 400), LIMITS).unwrap_err();
        assert!(e.message.contains("more than 10 times"), "{e}");
        assert!(image_header(&png(16, 160), LIMITS).is_ok());
        let pairs = vec![
            ("fx".to_string(), "1".to_string()),
            ("fx".to_string(), "2".to_string()),
        ];
        let e = unique_params(pairs).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("query"));
        assert!(e.message.contains("twice"), "{e}");
    }

    #[test]
    fn the_four_numbers_make_the_camera() {
        let i = intrinsics_from_params(
            &params(&[
                ("fx", "500"),
                ("fy", "501"),
                ("cx", "319.5"),
                ("cy", "179.5"),
                ("name", "q1"),
            ]),
            (640, 360),
        )
        .unwrap()
        .unwrap();
        assert_eq!(
            (i.camera.fx, i.camera.fy, i.camera.cx, i.camera.cy),
            (500.0, 501.0, 319.5, 179.5)
        );
        assert_eq!(i.name.as_deref(), Some("q1"));
        assert_eq!(
            intrinsics_from_params(&params(&[]), (640, 360)).unwrap(),
            None
        );
    }

    #[test]
    fn nan_negative_missing_and_unknown_values_name_their_field() {
        let size = (640, 360);
        let e = intrinsics_from_params(
            &params(&[("fx", "NaN"), ("fy", "1"), ("cx", "1"), ("cy", "1")]),
            size,
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("fx"));
        let e = intrinsics_from_params(
            &params(&[("fx", "5"), ("fy", "-1"), ("cx", "1"), ("cy", "1")]),
            size,
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("fy"));
        assert!(e.message.contains("positive"), "{e}");
        let e = intrinsics_from_params(&params(&[("fx", "5"), ("fy", "5"), ("cx", "1")]), size)
            .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("cy"));
        let e = intrinsics_from_params(
            &params(&[("fx", "5"), ("fy", "5"), ("cx", "1"), ("cy", "x")]),
            size,
        )
        .unwrap_err();
        assert!(e.message.contains("not a number"), "{e}");
        let e = intrinsics_from_params(&params(&[("focal", "5")]), size).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("query"));
        assert!(e.message.contains("\"focal\""), "{e}");
        // JSON: NaN is not JSON; a string is not a number; a negative focal length.
        let e =
            intrinsics_from_json(br#"{"fx": NaN, "fy": 1, "cx": 1, "cy": 1}"#, size).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("intrinsics"));
        let e =
            intrinsics_from_json(br#"{"fx": "5", "fy": 1, "cx": 1, "cy": 1}"#, size).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("fx"));
        let e =
            intrinsics_from_json(br#"{"fx": -5, "fy": 1, "cx": 1, "cy": 1}"#, size).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("fx"));
        let e = intrinsics_from_json(br#"{"fx": 5, "fy": 1, "cx": 1, "cy": 1, "k1": 0}"#, size)
            .unwrap_err();
        assert!(e.message.contains("k1"), "{e}");
    }

    #[test]
    fn a_colmap_line_converts_the_principal_point_and_must_fit_the_image() {
        let j = br#"{"camera": "PINHOLE 640 360 500 500 320 180"}"#;
        let i = intrinsics_from_json(j, (640, 360)).unwrap();
        // COLMAP's (320, 180) is reloc's (319.5, 179.5): the pixel-centre conventions differ.
        assert_eq!((i.camera.cx, i.camera.cy), (319.5, 179.5));
        let i = intrinsics_from_params(
            &params(&[("camera", "3 SIMPLE_PINHOLE 640 360 400 320 180")]),
            (640, 360),
        )
        .unwrap()
        .unwrap();
        assert_eq!((i.camera.fx, i.camera.fy), (400.0, 400.0));
        let e = intrinsics_from_json(j, (320, 180)).unwrap_err();
        assert!(e.message.contains("640x360"), "{e}");
        let e = intrinsics_from_json(
            br#"{"camera": "OPENCV 640 360 500 500 320 180 0.1 0 0 0"}"#,
            (640, 360),
        )
        .unwrap_err();
        assert!(e.message.contains("distortion"), "{e}");
        let e =
            intrinsics_from_json(br#"{"camera": "PINHOLE 640 360 500"}"#, (640, 360)).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("camera"));
        let e = intrinsics_from_json(
            br#"{"camera": "PINHOLE 640 360 500 500 320 180", "fx": 3}"#,
            (640, 360),
        )
        .unwrap_err();
        assert!(e.message.contains("not both"), "{e}");
    }
}

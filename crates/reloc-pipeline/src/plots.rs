//! PNG figures (plotters, bitmap backend, the DejaVu Sans font embedded in the binary).

use std::path::Path;
use std::sync::Once;

use crate::error::{PipelineError, Result};
use plotters::prelude::*;

static FONT: Once = Once::new();

pub(crate) fn ensure_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
        // Registration only fails for an invalid font file, which the embedded one is not.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// Colours of the series, in order (train, test, synthetic, ...).
pub const PALETTE: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];

fn err<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> PipelineError + '_ {
    move |e| PipelineError::Plot {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    }
}

/// Overlaid histograms (as density, so splits of different sizes compare) of several series
/// over `[lo, hi)` with `bins` bins.
pub fn histograms_png(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[(&str, &[f64])],
    lo: f64,
    hi: f64,
    bins: usize,
) -> Result<()> {
    ensure_font();
    let root = BitMapBackend::new(path, (900, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let width = (hi - lo) / bins as f64;
    let hists: Vec<Vec<f64>> = series
        .iter()
        .map(|(_, v)| {
            let h = reloc_geometry::stats::linear_histogram(v, lo, hi, bins);
            let n = v.len().max(1) as f64;
            h.into_iter().map(|c| c as f64 / n).collect()
        })
        .collect();
    let ymax = hists
        .iter()
        .flatten()
        .cloned()
        .fold(0.0, f64::max)
        .max(1e-6)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(lo..hi, 0.0..ymax)
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("fraction of frames")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err(path))?;
    for (k, ((name, _), h)) in series.iter().zip(&hists).enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(h.iter().enumerate().map(|(i, v)| {
                let x0 = lo + i as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width, *v)], c.mix(0.45).filled())
            }))
            .map_err(err(path))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err(path))?;
    root.present().map_err(err(path))?;
    Ok(())
}

/// One set of cameras on the bird's-eye plot: ground-plane positions and headings.
pub struct CameraSet<'a> {
    pub label: &'a str,
    /// `(x, y)` in the ground basis, metres.
    pub xy: Vec<(f64, f64)>,
    /// Heading in degrees in the same basis.
    pub yaw_deg: Vec<f64>,
}

/// Bird's-eye plot of camera centres with heading ticks (paper Fig. 1 style).
pub fn trajectory_png(path: &Path, title: &str, sets: &[CameraSet]) -> Result<()> {
    ensure_font();
    let all: Vec<(f64, f64)> = sets.iter().flat_map(|s| s.xy.iter().copied()).collect();
    if all.is_empty() {
        return Err(PipelineError::Plot {
            path: path.to_path_buf(),
            message: "no cameras to plot".into(),
        });
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in &all {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    // Equal axis scale where the picture allows it: a square for compact scenes, a wide
    // picture for elongated ones (a street); beyond 1400x380 px the second axis is stretched
    // (and says so) rather than squashing the cameras into a line.
    let (sx, sy) = ((x1 - x0).max(1e-3) * 1.08, (y1 - y0).max(1e-3) * 1.08);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (w_px, h_px, span_x, span_y, stretched) = if sy * 1.5 >= sx {
        let span = sx.max(sy);
        (900u32, 900u32, span, span, false)
    } else {
        let w_px = 1400u32;
        let plot_w = (w_px - 90) as f64;
        let h_px = ((plot_w * sy / sx) + 110.0).clamp(380.0, 900.0) as u32;
        let equal_y = sx * (h_px as f64 - 110.0) / plot_w;
        if equal_y >= sy {
            (w_px, h_px, sx, equal_y, false)
        } else {
            (w_px, h_px, sx, sy * 1.3, true)
        }
    };
    let span = span_x;
    let root = BitMapBackend::new(path, (w_px, h_px)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(
            (cx - span_x / 2.0)..(cx + span_x / 2.0),
            (cy - span_y / 2.0)..(cy + span_y / 2.0),
        )
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_desc("ground axis 1 (m)")
        .y_desc(if stretched {
            "ground axis 2 (m, stretched)"
        } else {
            "ground axis 2 (m)"
        })
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err(path))?;
    // Heading ticks of a fixed length on screen (in metres per axis when stretched).
    let tick_x = span / 60.0;
    let tick_y = tick_x * (span_y / span_x) * (w_px as f64 / h_px as f64);
    for (k, s) in sets.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(s.xy.iter().zip(&s.yaw_deg).map(|((x, y), yaw)| {
                let (sn, cs) = yaw.to_radians().sin_cos();
                PathElement::new(
                    vec![(*x, *y), (x + tick_x * cs, y + tick_y * sn)],
                    c.mix(0.6),
                )
            }))
            .map_err(err(path))?
            .label(s.label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        chart
            .draw_series(
                s.xy.iter()
                    .map(|(x, y)| Circle::new((*x, *y), 2, c.filled())),
            )
            .map_err(err(path))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err(path))?;
    root.present().map_err(err(path))?;
    Ok(())
}

/// Line plot of several `(x, y)` series.
pub fn lines_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    ensure_font();
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    if pts.is_empty() {
        return Err(PipelineError::Plot {
            path: path.to_path_buf(),
            message: "no points to plot".into(),
        });
    }
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    let (y0, y1) = (y0.min(0.0), if y1 > y0 { y1 * 1.05 } else { y0 + 1.0 });
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let root = BitMapBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err(path))?;
    for (k, (name, s)) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(
                s.iter()
                    .copied()
                    .filter(|p| p.0.is_finite() && p.1.is_finite()),
                c.stroke_width(2),
            ))
            .map_err(err(path))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err(path))?;
    root.present().map_err(err(path))?;
    Ok(())
}

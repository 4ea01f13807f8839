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

/// Colours of the series, in order (train, test, synthetic, ...): the twelve of Paul Tol's
/// "muted" and "bright" schemes, distinct for the up to 12 methods of a results figure.
pub const PALETTE: [RGBColor; 12] = [
    RGBColor(68, 119, 170),
    RGBColor(238, 102, 119),
    RGBColor(34, 136, 51),
    RGBColor(204, 187, 68),
    RGBColor(102, 204, 238),
    RGBColor(170, 51, 119),
    RGBColor(187, 187, 187),
    RGBColor(51, 34, 136),
    RGBColor(221, 204, 119),
    RGBColor(17, 119, 51),
    RGBColor(136, 34, 85),
    RGBColor(0, 0, 0),
];

/// Draws a figure of `size` with `draw` on an in-memory RGB canvas and writes it to `path` as a
/// PNG through [`crate::error::fs::save_image`] (atomically, with a plain error naming the
/// file when the write fails).
pub(crate) fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<()>,
) -> Result<()> {
    let mut buf = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw(&root)?;
    }
    let img =
        image::RgbImage::from_raw(size.0, size.1, buf).ok_or_else(|| PipelineError::Plot {
            path: path.to_path_buf(),
            message: "canvas of the wrong size".into(),
        })?;
    crate::error::fs::save_image(&img, path)
}

fn err<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> PipelineError + '_ {
    move |e| PipelineError::Plot {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    }
}

/// The legend box of every figure with series labels: at `position`, on white, framed, in
/// 14-pt type.
fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    path: &Path,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err(path))?;
    Ok(())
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
    draw_png(path, (900, 420), |root| {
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
        let mut chart = ChartBuilder::on(root)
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
        // plotters' default place for the legend.
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, path)?;
        root.present().map_err(err(path))?;
        Ok(())
    })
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
    draw_png(path, (w_px, h_px), |root| {
        root.fill(&WHITE).map_err(err(path))?;
        let mut chart = ChartBuilder::on(root)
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
        // plotters' default place for the legend.
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, path)?;
        root.present().map_err(err(path))?;
        Ok(())
    })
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
    draw_png(path, (900, 480), |root| {
        root.fill(&WHITE).map_err(err(path))?;
        let mut chart = ChartBuilder::on(root)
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
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
        }
        // plotters' default place for the legend.
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, path)?;
        root.present().map_err(err(path))?;
        Ok(())
    })
}

/// Ticks for a logarithmic axis over `[lo, hi]` (both positive): the values d x 10^k inside
/// it with d in 1..=9, thinned to d in {1, 2, 5} and then to d = 1 while there are more than
/// ten, so that a range narrower than a decade still gets labels.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let inside = |digits: &[f64]| -> Vec<f64> {
        let (k0, k1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        (k0..=k1)
            .flat_map(|k| digits.iter().map(move |d| d * 10f64.powi(k)))
            // Rounded to the digit, so that labels read 0.2, not 0.20000000000000004.
            .map(|v| format!("{v:.12e}").parse::<f64>().unwrap_or(v))
            .filter(|v| *v >= lo && *v <= hi)
            .collect()
    };
    let all = inside(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
    if all.len() <= 10 {
        return all;
    }
    let some = inside(&[1.0, 2.0, 5.0]);
    if some.len() <= 10 {
        return some;
    }
    inside(&[1.0])
}

/// Colours of [`log_curves_png`]'s reference lines, in order: black, then greys, none of them
/// in [`PALETTE`]'s first entries that the series take.
const REFERENCE_COLOURS: [RGBColor; 3] = [
    RGBColor(0, 0, 0),
    RGBColor(136, 136, 136),
    RGBColor(200, 200, 200),
];

/// A learning curve: one or more `(x, y)` series on logarithmic x and y axes, each point
/// marked, and `references` (e.g. the NN's error) as dashed horizontal lines, black then grey.
/// Every `x` and `y` must be positive and finite (a log axis has no place for the others): a
/// plot error names the series and point otherwise.
pub fn log_curves_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
    references: &[(String, f64)],
) -> Result<()> {
    ensure_font();
    let plot_err = |message: String| PipelineError::Plot {
        path: path.to_path_buf(),
        message,
    };
    for (name, pts) in series {
        if let Some((x, y)) = pts
            .iter()
            .find(|(x, y)| !(x.is_finite() && y.is_finite() && *x > 0.0 && *y > 0.0))
        {
            return Err(plot_err(format!(
                "series {name:?}: point ({x}, {y}) cannot go on logarithmic axes"
            )));
        }
    }
    if let Some((name, y)) = references
        .iter()
        .find(|(_, y)| !(y.is_finite() && *y > 0.0))
    {
        return Err(plot_err(format!(
            "reference {name:?}: {y} cannot go on a logarithmic axis"
        )));
    }
    let xs = || series.iter().flat_map(|s| s.1.iter().map(|p| p.0));
    let ys = || {
        series
            .iter()
            .flat_map(|s| s.1.iter().map(|p| p.1))
            .chain(references.iter().map(|r| r.1))
    };
    let (x0, x1) = (xs().fold(f64::MAX, f64::min), xs().fold(0.0, f64::max));
    let (y0, y1) = (ys().fold(f64::MAX, f64::min), ys().fold(0.0, f64::max));
    if x1 <= 0.0 {
        return Err(plot_err("no points to plot".into()));
    }
    // A margin of 15% each side in log space (and a decade where all values are one).
    let (x0, x1) = if x1 > x0 {
        (x0 / 1.15, x1 * 1.15)
    } else {
        (x0 / 3.0, x0 * 3.0)
    };
    let (y0, y1) = if y1 > y0 {
        (y0 / 1.15, y1 * 1.15)
    } else {
        (y0 / 3.0, y0 * 3.0)
    };
    draw_png(path, (900, 520), |root| {
        root.fill(&WHITE).map_err(err(path))?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(
                (x0..x1).log_scale().with_key_points(log_ticks(x0, x1)),
                (y0..y1).log_scale().with_key_points(log_ticks(y0, y1)),
            )
            .map_err(err(path))?;
        chart
            .configure_mesh()
            .x_desc(format!("{x_label}, logarithmic"))
            .y_desc(format!("{y_label}, logarithmic"))
            .x_label_formatter(&|v| format!("{v}"))
            .y_label_formatter(&|v| format!("{v}"))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err(path))?;
        for (k, (name, y)) in references.iter().enumerate() {
            let c = REFERENCE_COLOURS[k % REFERENCE_COLOURS.len()];
            chart
                .draw_series(DashedLineSeries::new(
                    [(x0, *y), (x1, *y)],
                    6,
                    4,
                    c.stroke_width(2),
                ))
                .map_err(err(path))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
        }
        for (k, (name, pts)) in series.iter().enumerate() {
            let c = PALETTE[k % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(err(path))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(err(path))?;
        }
        // Between the curves (low) and the NN's line (high), where neither is drawn.
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, path)?;
        root.present().map_err(err(path))?;
        Ok(())
    })
}

/// One method's errors for [`error_curves_png`].
pub struct CurveSeries<'a> {
    pub label: &'a str,
    /// Per-query errors (any order; non-finite ones count as failed, off the right end).
    pub errors: Vec<f64>,
    /// Drawn dashed (diagnostic rows, e.g. an oracle NN).
    pub dashed: bool,
    /// Colour index into [`PALETTE`] (rows of one model share it).
    pub colour: usize,
}

/// Cumulative error curves (fraction of queries with error at most x) on a logarithmic x axis
/// from the smallest positive error to the largest finite one, one colour per method (dashed
/// for diagnostic rows), the legend to the right of the data.
pub fn error_curves_png(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[CurveSeries],
) -> Result<()> {
    ensure_font();
    let finite = || {
        series
            .iter()
            .flat_map(|s| s.errors.iter().copied())
            .filter(|e| e.is_finite() && *e > 0.0)
    };
    let lo = finite().fold(f64::MAX, f64::min);
    let hi = finite().fold(0.0, f64::max);
    if !(lo.is_finite() && hi > 0.0 && lo < f64::MAX) {
        return Err(PipelineError::Plot {
            path: path.to_path_buf(),
            message: "no positive errors to plot".into(),
        });
    }
    let (x0, x1) = (lo * 0.9, if hi > lo { hi * 1.1 } else { lo * 10.0 });
    draw_png(path, (1200, 560), |root| {
        root.fill(&WHITE).map_err(err(path))?;
        let (plot_area, legend_area) = root.split_horizontally(820);
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(60)
            .build_cartesian_2d((x0..x1).log_scale(), 0.0..1.0)
            .map_err(err(path))?;
        chart
            .configure_mesh()
            .x_desc(format!("{x_label}, logarithmic"))
            .y_desc("fraction of queries")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err(path))?;
        for s in series {
            let mut e: Vec<f64> = s.errors.iter().copied().filter(|e| e.is_finite()).collect();
            e.sort_by(f64::total_cmp);
            let n = s.errors.len().max(1) as f64;
            // The step curve, from the axis' left end.
            let mut pts = vec![(x0, 0.0)];
            for (i, v) in e.iter().enumerate() {
                let x = v.max(x0);
                pts.push((x, i as f64 / n));
                pts.push((x, (i + 1) as f64 / n));
            }
            pts.push((x1, e.len() as f64 / n));
            let c = PALETTE[s.colour % PALETTE.len()];
            if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 6, 4, c.stroke_width(2)))
                    .map_err(err(path))?;
            } else {
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                    .map_err(err(path))?;
            }
        }
        // The legend beside the data: a line sample and the label per method.
        let row_h = 22;
        for (k, s) in series.iter().enumerate() {
            let y = 60 + k as i32 * row_h;
            let c = PALETTE[s.colour % PALETTE.len()];
            let sample: Vec<(i32, i32)> = if s.dashed {
                vec![(8, y), (16, y)]
            } else {
                vec![(8, y), (36, y)]
            };
            legend_area
                .draw(&PathElement::new(sample, c.stroke_width(3)))
                .map_err(err(path))?;
            if s.dashed {
                legend_area
                    .draw(&PathElement::new(vec![(24, y), (36, y)], c.stroke_width(3)))
                    .map_err(err(path))?;
            }
            legend_area
                .draw(&Text::new(
                    s.label.to_string(),
                    (44, y - 7),
                    ("sans-serif", 14).into_font(),
                ))
                .map_err(err(path))?;
        }
        root.present().map_err(err(path))?;
        Ok(())
    })
}

/// A query on the ground plane: true `(x, y)`, predicted `(x, y)`, translation error in metres.
pub type PlacedQuery = ((f64, f64), (f64, f64), f64);

/// One panel of [`birdseye_predictions_png`]: per query its true and predicted ground
/// positions and its translation error.
pub struct PredictionPanel<'a> {
    pub label: &'a str,
    /// `(true (x, y), predicted (x, y), error m)` per query.
    pub queries: Vec<PlacedQuery>,
}

/// A bird's-eye figure of the test set per panel (paper Fig. 1 style): true positions (black),
/// predicted positions (dots), and a line from each true to its predicted position coloured by
/// the error (green small → red at the panels' 90th percentile and above, said in the caption).
pub fn birdseye_predictions_png(
    path: &Path,
    title: &str,
    panels: &[PredictionPanel],
) -> Result<()> {
    ensure_font();
    let all: Vec<(f64, f64)> = panels
        .iter()
        .flat_map(|p| p.queries.iter().flat_map(|q| [q.0, q.1]))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    if all.is_empty() {
        return Err(PipelineError::Plot {
            path: path.to_path_buf(),
            message: "no queries to plot".into(),
        });
    }
    let mut errs: Vec<f64> = panels
        .iter()
        .flat_map(|p| p.queries.iter().map(|q| q.2))
        .filter(|e| e.is_finite())
        .collect();
    errs.sort_by(f64::total_cmp);
    let p90 = errs
        .get((errs.len() * 9 / 10).min(errs.len().saturating_sub(1)))
        .copied()
        .unwrap_or(1.0)
        .max(1e-9);
    let (mut x0, mut x1, mut y0, mut y1) = all
        .iter()
        .fold((f64::MAX, f64::MIN, f64::MAX, f64::MIN), |a, p| {
            (a.0.min(p.0), a.1.max(p.0), a.2.min(p.1), a.3.max(p.1))
        });
    // Equal scales on both axes, with a margin, unless the scene is long and thin (a street):
    // then each axis spans its own data and the title says the axes are not to scale.
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (hx, hy) = (
        ((x1 - x0) / 2.0 * 1.05).max(1e-6),
        ((y1 - y0) / 2.0 * 1.05).max(1e-6),
    );
    let stretched = hx.max(hy) > 3.0 * hx.min(hy);
    let (hx, hy) = if stretched {
        (hx, hy)
    } else {
        (hx.max(hy), hx.max(hy))
    };
    (x0, x1, y0, y1) = (cx - hx, cx + hx, cy - hy, cy + hy);
    let title = if stretched {
        format!("{title}, axes not to scale")
    } else {
        title.to_string()
    };
    let w = 560 * panels.len().max(1) as u32;
    draw_png(path, (w, 620), |root| {
        root.fill(&WHITE).map_err(err(path))?;
        let root = root
            .titled(
                &format!(
                    "{title} (line colour: error, green 0 → red ≥ {p90:.2} m, the 90th percentile)"
                ),
                ("sans-serif", 18),
            )
            .map_err(err(path))?;
        let areas = root.split_evenly((1, panels.len().max(1)));
        for (panel, area) in panels.iter().zip(&areas) {
            let mut chart = ChartBuilder::on(area)
                .caption(panel.label, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(40)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(err(path))?;
            chart
                .configure_mesh()
                .x_desc("m")
                .y_desc("m")
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(err(path))?;
            for &(t, p, e) in &panel.queries {
                let f = (e / p90).clamp(0.0, 1.0);
                let c = RGBColor(
                    (40.0 + 200.0 * f) as u8,
                    (170.0 * (1.0 - f) + 30.0) as u8,
                    40,
                );
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![t, p],
                        c.stroke_width(1),
                    )))
                    .map_err(err(path))?;
                chart
                    .draw_series(std::iter::once(Circle::new(p, 2, c.filled())))
                    .map_err(err(path))?;
            }
            chart
                .draw_series(
                    panel
                        .queries
                        .iter()
                        .map(|q| Circle::new(q.0, 2, BLACK.filled())),
                )
                .map_err(err(path))?;
        }
        root.present().map_err(err(path))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ticks of a log axis: every digit inside a narrow range, 1-2-5 over a few decades.
    #[test]
    fn log_ticks_label_narrow_and_wide_ranges() {
        assert_eq!(log_ticks(2.4, 5.5), vec![3.0, 4.0, 5.0]);
        assert_eq!(
            log_ticks(300.0, 800.0),
            vec![300.0, 400.0, 500.0, 600.0, 700.0, 800.0]
        );
        // 300..8000 holds 15 digit ticks: thinned to 1-2-5.
        assert_eq!(
            log_ticks(300.0, 8000.0),
            vec![500.0, 1000.0, 2000.0, 5000.0]
        );
        assert_eq!(
            log_ticks(300.0, 80000.0),
            vec![500.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 50000.0]
        );
        assert_eq!(log_ticks(0.15, 0.45), vec![0.2, 0.3, 0.4]);
    }

    /// Two series and a reference on log axes: both series' colours are drawn; a zero (which
    /// a log axis cannot show) is refused with the series and the point named, not drawn.
    #[test]
    fn log_curves_draw_series_and_refuse_zero() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("l.png");
        let series = vec![
            (
                "real only".to_string(),
                vec![(400.0, 3.4), (1600.0, 2.95), (6400.0, 2.7)],
            ),
            (
                "OoD".to_string(),
                vec![(400.0, 3.5), (1600.0, 3.04), (6400.0, 2.6)],
            ),
        ];
        let nn = vec![("the NN".to_string(), 4.77)];
        log_curves_png(&png, "t", "steps", "median m", &series, &nn).unwrap();
        let img = image::open(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (900, 520));
        for c in &PALETTE[..2] {
            assert!(img.pixels().any(|p| p.0 == [c.0, c.1, c.2]));
        }
        let bad = vec![("OoD".to_string(), vec![(0.0, 3.0)])];
        let e = log_curves_png(&png, "t", "steps", "m", &bad, &[]).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("\"OoD\"") && msg.contains("(0, 3)"), "{msg}");
        let e = log_curves_png(&png, "t", "s", "m", &series, &[("nn".into(), -1.0)]).unwrap_err();
        assert!(e.to_string().contains("\"nn\""), "{e}");
    }

    /// Twelve methods, twelve colours; the figure draws every one of them (each colour's pixels
    /// are found in the image) and a dashed row.
    #[test]
    fn error_curves_give_each_method_its_colour() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("c.png");
        let labels: Vec<String> = (0..12).map(|k| format!("method {k}")).collect();
        let series: Vec<CurveSeries> = labels
            .iter()
            .enumerate()
            .map(|(k, l)| CurveSeries {
                label: l,
                errors: (1..50).map(|i| (i as f64) * 0.1 * (k + 1) as f64).collect(),
                dashed: k == 11,
                colour: k,
            })
            .collect();
        error_curves_png(&png, "t", "translation error (m)", &series).unwrap();
        let img = image::open(&png).unwrap().to_rgb8();
        for (k, c) in PALETTE.iter().enumerate() {
            let found = img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
            assert!(found, "colour {k} missing");
        }
        for (i, a) in PALETTE.iter().enumerate() {
            for b in &PALETTE[i + 1..] {
                assert_ne!((a.0, a.1, a.2), (b.0, b.1, b.2));
            }
        }
    }
}

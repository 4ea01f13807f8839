//! Figures of a learning curve (issue 35): median translation and rotation against training
//! steps or against the number of synthetic views, on logarithmic axes, with the NN's medians
//! as dashed lines. Reads the table `tools/learning_curve.sh` writes:
//!
//! ```text
//! series<TAB>x<TAB>median_m<TAB>median_deg
//! real only<TAB>1600<TAB>2.95<TAB>7.69
//! NN<TAB>-<TAB>4.77<TAB>21.89        (a reference: x is "-")
//! ```
//!
//! Usage: `learning_curve TABLE.tsv OUT_PREFIX X_LABEL` writes `OUT_PREFIX_m.png` and
//! `OUT_PREFIX_deg.png`. A malformed line is an error naming the file and the line.

use std::process::ExitCode;

type Series = Vec<(String, Vec<(f64, f64)>)>;
/// A point of the table: x, median metres, median degrees.
type Point = (f64, f64, f64);

/// Per series in first-seen order, `(x, median m)` and `(x, median °)`; references apart.
struct Table {
    metres: Series,
    degrees: Series,
    references: Vec<(String, f64, f64)>,
}

fn read_table(path: &str) -> Result<Table, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    // Per series in first-seen order, its `(x, m, deg)` points.
    let mut points: Vec<(String, Vec<Point>)> = Vec::new();
    let mut references = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let at = |what: &str| format!("{path}:{}: {what}: {line:?}", n + 1);
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split('\t').collect();
        let [name, x, m, deg] = cols[..] else {
            return Err(at(
                "expected 4 tab-separated columns (series, x, median_m, median_deg)",
            ));
        };
        let num = |field: &str, v: &str| {
            v.parse::<f64>()
                .map_err(|_| at(&format!("{field} is not a number")))
        };
        let (m, deg) = (num("median_m", m)?, num("median_deg", deg)?);
        if x == "-" {
            references.push((name.to_string(), m, deg));
            continue;
        }
        let x = num("x", x)?;
        match points.iter_mut().find(|(n, _)| n == name) {
            Some((_, pts)) => pts.push((x, m, deg)),
            None => points.push((name.to_string(), vec![(x, m, deg)])),
        }
    }
    let mut metres = Vec::new();
    let mut degrees = Vec::new();
    for (name, mut pts) in points {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        metres.push((name.clone(), pts.iter().map(|p| (p.0, p.1)).collect()));
        degrees.push((name, pts.iter().map(|p| (p.0, p.2)).collect()));
    }
    if metres.is_empty() {
        return Err(format!("{path}: no points (only a header or references)"));
    }
    Ok(Table {
        metres,
        degrees,
        references,
    })
}

fn run(args: &[String]) -> Result<(), String> {
    let [table, prefix, x_label] = args else {
        return Err("usage: learning_curve TABLE.tsv OUT_PREFIX X_LABEL".into());
    };
    let t = read_table(table)?;
    let refs_m: Vec<(String, f64)> = t.references.iter().map(|r| (r.0.clone(), r.1)).collect();
    let refs_deg: Vec<(String, f64)> = t.references.iter().map(|r| (r.0.clone(), r.2)).collect();
    for (unit, series, refs) in [("m", &t.metres, &refs_m), ("deg", &t.degrees, &refs_deg)] {
        let path = format!("{prefix}_{unit}.png");
        let y_label = if unit == "m" {
            "median translation error (m)"
        } else {
            "median rotation error (°)"
        };
        reloc_pipeline::plots::log_curves_png(
            std::path::Path::new(&path),
            &format!(
                "median {} against {x_label}",
                if unit == "m" { "metres" } else { "degrees" }
            ),
            x_label,
            y_label,
            series,
            refs,
        )
        .map_err(|e| e.to_string())?;
        println!("wrote {path}");
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("learning_curve: {e}");
            ExitCode::FAILURE
        }
    }
}

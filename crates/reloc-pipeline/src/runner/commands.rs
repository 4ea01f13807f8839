//! `commands.txt`: the single `reloc` commands that do what [`super::run_plan`] does, each
//! stage's artefacts in the same folders, one `reloc localize` per row of the results table
//! (derived from its [`Row`]) and the `reloc eval` that scores them under the table's labels.
//! (The results stage localises and evaluates in one process, sharing retrieval and features;
//! these commands do it one row at a time, on the same images at the same size, and give the same
//! numbers; checked on the quick demo's fused-depth refinement row. Where the depth stage left
//! frames out, a refinement row's single command still reads every training frame.) The reloc CLI's tests parse every line with the CLI's own
//! definitions.

use std::path::Path;

use super::rows::{Nn, Row};
use super::RunPlan;
use crate::options::SevenScenesReading;

/// `s` quoted for a POSIX shell by shlex (a string with a NUL byte, which no shell can pass,
/// is written as Rust shows it).
pub(crate) fn shell_quote_str(s: &str) -> String {
    shlex::try_quote(s)
        .map(|c| c.into_owned())
        .unwrap_or_else(|_| format!("{s:?}"))
}

/// `p` quoted for a POSIX shell (see [`shell_quote_str`]).
pub(crate) fn shell_quote(p: &Path) -> String {
    shell_quote_str(&p.display().to_string())
}

/// The file the results stage writes the refinement's config to (what ran, after any
/// fallback): `reloc localize --refine-config` reads it.
pub const REFINE_CONFIG: &str = "results/refine_config.json";

/// The commands of a run. `working_short_side`: the short side of the map images as the run
/// reads them (the depth stage's). `rows`: the results table's rows once the results stage has
/// run ([`super::results::all_rows`]; `None`: the localisation and evaluation lines are not
/// known yet and a comment says so).
pub fn commands_txt(
    dataset: &Path,
    plan: &RunPlan,
    oracle_max_rotation_deg: f64,
    working_short_side: u32,
    out: &Path,
    rows: Option<&[Row]>,
) -> String {
    let c = Commands {
        dataset: shell_quote(dataset),
        reloc: format!("reloc {}", reader_flags(plan)),
        plan,
        out,
        oracle_max_rotation_deg,
        working_short_side,
    };
    let mut s = String::from(
        "# The stages of this run as single reloc commands (run from the folder reloc ran in).\n\n",
    );
    s.push_str(&c.stage_lines());
    s.push_str(&c.train_lines());
    match rows {
        Some(rows) => {
            let mut preds = Vec::new();
            for row in rows {
                match c.localize_line(row) {
                    Some(line) => {
                        s.push_str(&line);
                        preds.push(c.pred_flag(row));
                    }
                    None => s.push_str(&format!(
                        "# {}: the NN of `reloc localize --model {} --retrieval gem`, read as the NN's own pose (no single command gives it; results/predictions_{}.json)\n",
                        row.label(),
                        c.o("train-ood"),
                        row.slug()
                    )),
                }
            }
            s.push_str(&format!(
                "{}eval {} --gt {} --out {}\n",
                c.reloc,
                preds.join(" "),
                c.dataset,
                c.o("eval")
            ));
        }
        None => s.push_str(
            "# (the localisation and evaluation commands follow once the results stage has run)\n",
        ),
    }
    s
}

/// The global flags of how the dataset was read (`--seven-scenes kinect`, `--skip-bad`), each
/// followed by a space.
fn reader_flags(plan: &RunPlan) -> String {
    let mut s = String::new();
    if plan.reader == SevenScenesReading::Kinect {
        s.push_str("--seven-scenes kinect ");
    }
    if plan.skipped.is_some() {
        s.push_str("--skip-bad ");
    }
    s
}

struct Commands<'a> {
    /// The dataset, quoted.
    dataset: String,
    /// `reloc ` and the reader's global flags.
    reloc: String,
    plan: &'a RunPlan,
    out: &'a Path,
    oracle_max_rotation_deg: f64,
    working_short_side: u32,
}

impl Commands<'_> {
    /// `out/sub`, quoted.
    fn o(&self, sub: &str) -> String {
        shell_quote(&self.out.join(sub))
    }

    /// Analysis, depth, synthesis and the synthesis check.
    fn stage_lines(&self) -> String {
        let (r, d, p) = (&self.reloc, &self.dataset, self.plan);
        let short_side = p
            .depth
            .short_side
            .map(|s| format!(" --short-side {s}"))
            .unwrap_or_default();
        let scene = p
            .scene_preset
            .map(|s| format!(" --scene {}", s.name()))
            .unwrap_or_default();
        let k: Vec<String> = p.check.k.iter().map(|k| k.to_string()).collect();
        format!(
            "{r}analyze --dataset {d} --out {}\n\
             {r}depth --dataset {d} --sparse {} --dense {}{short_side} --split train --seed {} --out {}\n\
             {r}synth --dataset {d} --depth {} --synth out --per-image 1{scene} --seed {} --out {}\n\
             {r}synth-check --dataset {d} --depth {} --k {} --stride {} --short-side {}\n",
            self.o("analysis"),
            shell_quote_str(&p.depth.sparse.to_string()),
            shell_quote_str(&p.depth.dense.to_string()),
            p.depth.seed,
            self.o("depth"),
            self.o("depth"),
            p.seed,
            self.o("synth-ood"),
            self.o("depth"),
            k.join(","),
            p.check.stride,
            p.check.short_side
        )
    }

    /// One `reloc train` per model.
    fn train_lines(&self) -> String {
        let p = self.plan;
        let mut common = String::new();
        if let Some(e) = p.epochs {
            common.push_str(&format!(" --epochs {e}"));
        }
        if let Some(s) = p.steps {
            common.push_str(&format!(" --steps {s}"));
        }
        if let Some(r) = p.pool_refresh {
            common.push_str(&format!(" --pool-refresh {r}"));
        }
        if let Some([rows, cols]) = p.token_grid {
            common.push_str(&format!(" --token-grid {rows}x{cols}"));
        }
        if let Some(s) = p.scene_preset {
            common.push_str(&format!(" --scene {}", s.name()));
        }
        if let Some(w) = p.train_weights.as_ref().or(p.imagenet_weights.as_ref()) {
            common.push_str(&format!(" --backbone-weights {}", shell_quote(w)));
        }
        if p.cpu_replicas > 1 {
            common.push_str(&format!(
                " --devices {}",
                vec!["cpu"; p.cpu_replicas].join(",")
            ));
        }
        let mut s = String::new();
        for m in p.models() {
            s.push_str(&format!(
                "{}train --dataset {} --depth {} --synth {} --preset {}{common}{} --feature-cache {} --resume --seed {} --out {}\n",
                self.reloc,
                self.dataset,
                self.o("depth"),
                crate::train::synth_mode_name(m.synth()),
                p.train_preset,
                if m.mlp() { " --head mlp" } else { "" },
                self.o("feature-cache"),
                p.seed,
                self.o(m.dir_name())
            ));
        }
        s
    }

    /// The output folder of `row`'s `reloc localize`.
    fn loc_dir(&self, row: &Row) -> std::path::PathBuf {
        self.out.join("loc").join(row.slug())
    }

    /// `reloc localize` giving `row`'s predictions (`None`: no single command does).
    fn localize_line(&self, row: &Row) -> Option<String> {
        let p = self.plan;
        let mut s = format!("{}localize --dataset {}", self.reloc, self.dataset);
        match row.model {
            Some(m) => {
                s.push_str(&format!(" --model {}", self.o(m.dir_name())));
                // A head that reads the map's depth reads the fused depth it was trained with.
                if reloc_train::TrainConfig::preset(&p.train_preset)
                    .is_some_and(|c| c.model.head.needs_nn_geometry())
                {
                    s.push_str(&format!(" --depth {}", self.o("depth")));
                }
            }
            // Retrieval only with the trained backbone's GeM: `--model` would regress.
            None if row.nn == Nn::BackboneGem => return None,
            None => {}
        }
        s.push_str(&format!(" --retrieval {}", row.nn.retrieval_flag()));
        match row.nn {
            Nn::ImagenetGem { .. } => {
                if let Some(w) = &p.imagenet_weights {
                    s.push_str(&format!(" --imagenet-weights {}", shell_quote(w)));
                }
            }
            Nn::Oracle => s.push_str(&format!(
                " --oracle-max-rotation-deg {}",
                self.oracle_max_rotation_deg
            )),
            _ => {}
        }
        // Without a model the images are resized for retrieval to the run's working size.
        if row.model.is_none() {
            s.push_str(&format!(" --short-side {}", self.working_short_side));
        }
        if row.take == reloc_train::Take::Rotation {
            s.push_str(" --take rotation");
        }
        if let Some(depth) = row.refine {
            s.push_str(&format!(
                " --refine pnp --refine-config {}",
                self.o(REFINE_CONFIG)
            ));
            if depth == super::rows::RefineDepth::Fused {
                s.push_str(&format!(" --refine-depth {}", self.o("depth")));
            }
            s.push_str(&format!(" --seed {}", p.seed));
        }
        s.push_str(&format!(" --out {}\n", shell_quote(&self.loc_dir(row))));
        Some(s)
    }

    /// `--pred 'label=…/predictions.json'` of `row` for `reloc eval`.
    fn pred_flag(&self, row: &Row) -> String {
        format!(
            "--pred {}",
            shell_quote_str(&format!(
                "{}={}",
                row.label(),
                self.loc_dir(row).join("predictions.json").display()
            ))
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_quoted_for_the_shell() {
        assert_eq!(shell_quote(Path::new("/data/kitchen")), "/data/kitchen");
        for odd in [
            "/my data/it's",
            "/d/$HOME;rm -rf x",
            "/d/a\"b`c`",
            "/d/*.png",
        ] {
            let quoted = shell_quote(Path::new(odd));
            assert_eq!(
                shlex::split(&quoted),
                Some(vec![odd.to_string()]),
                "{quoted}"
            );
        }
    }
}

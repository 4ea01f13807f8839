//! The stage engine: a stage runs once; its typed result is kept in `<stage>/stage.json` and
//! read back, as that type, by every later run (so a run resumes where it stopped).

use std::path::Path;
use std::time::Instant;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{fs, Context, Result};
use crate::Progress;

/// `<stage>/stage.json`: the stage's name, time and typed result.
#[derive(Serialize, Deserialize)]
struct StageRecord<T> {
    stage: String,
    seconds: f64,
    info: T,
}

/// One row of the timings table: stage, seconds, whether it was done by an earlier run.
pub type Timing = (String, f64, bool);

/// Whether stage `name` of the run in `out` has finished.
pub fn is_done(out: &Path, name: &str) -> bool {
    out.join(name).join("stage.json").is_file()
}

/// Runs `f` as stage `name` unless `out/name/stage.json` holds its result already (then that
/// result is read back, as `T`: a file of another shape is an error naming it).
pub fn run_stage<T: Serialize + DeserializeOwned>(
    out: &Path,
    name: &str,
    timings: &mut Vec<Timing>,
    progress: &dyn Progress,
    f: impl FnOnce(&Path) -> Result<T>,
) -> Result<T> {
    let dir = out.join(name);
    let marker = dir.join("stage.json");
    if marker.is_file() {
        let rec: StageRecord<T> = fs::read_json(&marker).with_context(|| {
            format!(
                "demo stage `{name}` was done by an earlier run but its result does not read (delete {} to run it again)",
                dir.display()
            )
        })?;
        progress.message(&format!("[reloc] {name}: done earlier, skipped"));
        timings.push((name.into(), rec.seconds, true));
        return Ok(rec.info);
    }
    progress.message(&format!("[reloc] {name} ..."));
    let t = Instant::now();
    let info = f(&dir).with_context(|| format!("demo stage `{name}`"))?;
    let seconds = t.elapsed().as_secs_f64();
    // Atomic: a kill while writing must not leave a partial marker that skips the stage.
    fs::write_json(
        &marker,
        &StageRecord {
            stage: name.to_string(),
            seconds,
            info: &info,
        },
    )?;
    timings.push((name.into(), seconds, false));
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::TrainStage;

    /// A stage runs once; a rerun reads its typed result back without running it; a record of
    /// another shape (an older format, a hand edit) is an error naming the file, not NaN.
    #[test]
    fn stages_resume_typed_and_refuse_foreign_records() {
        let dir = tempfile::tempdir().unwrap();
        let mut timings = Vec::new();
        assert!(!is_done(dir.path(), "s"));
        let first = run_stage(dir.path(), "s", &mut timings, &crate::Silent, |_| {
            Ok(TrainStage {
                real_pairs: 7,
                metrics: Vec::new(),
            })
        })
        .unwrap();
        assert_eq!(first.real_pairs, 7);
        assert!(is_done(dir.path(), "s"));
        let again: TrainStage = run_stage(dir.path(), "s", &mut timings, &crate::Silent, |_| {
            panic!("a finished stage must not run again")
        })
        .unwrap();
        assert_eq!(again.real_pairs, 7);
        assert!(timings[1].2, "the rerun is marked as from an earlier run");
        fs::write(
            &dir.path().join("s/stage.json"),
            r#"{"stage": "s", "seconds": 1.0, "info": {"pairs": 7}}"#,
        )
        .unwrap();
        let err = run_stage::<TrainStage>(dir.path(), "s", &mut timings, &crate::Silent, |_| {
            panic!("not run")
        })
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("stage.json") && err.contains("real_pairs"),
            "{err}"
        );
    }
}

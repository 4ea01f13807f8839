//! Spellings of earlier versions, still read: each is rewritten to today's before the command
//! line is parsed, with a warning naming both (they are hidden from `--help`).
//!
//! | command | earlier | today |
//! |---|---|---|
//! | `demo`, `world generate` | `--preset street\|room` | `--world` |
//! | `synth` | `--preset outdoor\|indoor`, `--mode` | `--scene`, `--synth` |
//! | `train`, `run`, `bench pipeline` | `--scene-preset` | `--scene` |
//! | `localize` | `--refine-preset` | `--scene` |
//! | `index build` | `--descriptor histogram\|thumbnail\|gem`, `--descriptor gem-weights` | `--retrieval`, `--gem-weights FILE` alone |
//! | `analyze`, `synth-check`, `split`, `index build\|query` | the dataset as the first argument | `--dataset` |

use std::ffi::OsString;

/// `(command, earlier flag, today's flag)`.
const RENAMED: &[(&str, &str, &str)] = &[
    ("demo", "--preset", "--world"),
    ("world generate", "--preset", "--world"),
    ("synth", "--preset", "--scene"),
    ("synth", "--mode", "--synth"),
    ("train", "--scene-preset", "--scene"),
    ("run", "--scene-preset", "--scene"),
    ("bench pipeline", "--scene-preset", "--scene"),
    ("localize", "--refine-preset", "--scene"),
    ("index build", "--descriptor", "--retrieval"),
];

/// The commands that took the dataset as their first argument.
const POSITIONAL_DATASET: &[&str] = &[
    "analyze",
    "synth-check",
    "split",
    "index build",
    "index query",
];

/// Commands with subcommands.
const GROUPS: &[&str] = &["world", "bench", "index", "weights"];

/// Global flags that take a value (the command is the first word after the globals).
const GLOBAL_WITH_VALUE: &[&str] = &["--seven-scenes"];

/// `args` (the program name first) with earlier spellings rewritten, and a warning for each.
pub fn rewrite(args: Vec<OsString>) -> (Vec<OsString>, Vec<String>) {
    let words: Vec<Option<&str>> = args.iter().map(|a| a.to_str()).collect();
    // The command: the first word after the program name that is not a global flag or its
    // value; a group's subcommand is the next word.
    let mut i = 1;
    while i < words.len() {
        match words[i] {
            Some(w) if GLOBAL_WITH_VALUE.contains(&w) => i += 2,
            Some(w) if w.starts_with('-') => i += 1,
            _ => break,
        }
    }
    let Some(Some(first)) = words.get(i).copied() else {
        return (args, Vec::new());
    };
    let mut command = first.to_string();
    let mut start = i + 1;
    if GROUPS.contains(&first) {
        if let Some(Some(sub)) = words.get(i + 1).copied() {
            command = format!("{first} {sub}");
            start = i + 2;
        }
    }
    let mut out: Vec<OsString> = args[..start].to_vec();
    let mut warnings = Vec::new();
    let mut dataset_seen = false;
    let mut k = start;
    while k < args.len() {
        let Some(w) = words[k] else {
            out.push(args[k].clone());
            k += 1;
            continue;
        };
        if w == "--" {
            out.extend(args[k..].iter().cloned());
            break;
        }
        let (flag, value) = match w.split_once('=') {
            Some((f, v)) if f.starts_with("--") => (f, Some(v)),
            _ => (w, None),
        };
        if flag == "--dataset" {
            dataset_seen = true;
        }
        // `index build --descriptor gem-weights`: `--gem-weights FILE` alone says it now.
        if command == "index build" && flag == "--descriptor" {
            let inline = value.is_some();
            let v = value.or_else(|| words.get(k + 1).copied().flatten());
            if v == Some("gem-weights") {
                warnings.push(
                    "`reloc index build --descriptor gem-weights` is now `--gem-weights FILE` alone (the old spelling still works, for now)".into(),
                );
                k += if inline { 1 } else { 2 };
                continue;
            }
        }
        if let Some((_, old, new)) = RENAMED.iter().find(|(c, o, _)| *c == command && *o == flag) {
            warnings.push(format!(
                "`reloc {command} {old}` is now `{new}` (the old spelling still works, for now)"
            ));
            out.push(match value {
                Some(v) => format!("{new}={v}").into(),
                None => (*new).into(),
            });
            k += 1;
            continue;
        }
        // The first bare word of a command that took its dataset that way (every flag of
        // those commands takes a value except the ones listed).
        if !w.starts_with('-') && !dataset_seen && POSITIONAL_DATASET.contains(&command.as_str()) {
            let prev_is_flag_with_value = k > start
                && words[k - 1].is_some_and(|p| {
                    p.starts_with("--") && !p.contains('=') && !SWITCHES.contains(&p)
                });
            if !prev_is_flag_with_value {
                warnings.push(format!(
                    "`reloc {command} DATASET` is now `reloc {command} --dataset DATASET` (the old spelling still works, for now)"
                ));
                out.push("--dataset".into());
                out.push(args[k].clone());
                dataset_seen = true;
                k += 1;
                continue;
            }
        }
        out.push(args[k].clone());
        k += 1;
    }
    (out, warnings)
}

/// The flags without a value of the commands in [`POSITIONAL_DATASET`] (and the globals).
const SWITCHES: &[&str] = &[
    "--json",
    "--allow-outside-files",
    "--skip-bad",
    "--help",
    "--version",
];

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<OsString> {
        s.split(' ').map(OsString::from).collect()
    }

    fn rewritten(s: &str) -> (String, usize) {
        let (out, warnings) = rewrite(words(s));
        let out: Vec<String> = out
            .iter()
            .map(|w| w.to_string_lossy().into_owned())
            .collect();
        (out.join(" "), warnings.len())
    }

    #[test]
    fn earlier_spellings_become_todays() {
        assert_eq!(
            rewritten("reloc demo --preset room --quick"),
            ("reloc demo --world room --quick".into(), 1)
        );
        assert_eq!(
            rewritten("reloc --seven-scenes kinect synth --dataset d --preset=indoor --mode in"),
            (
                "reloc --seven-scenes kinect synth --dataset d --scene=indoor --synth in".into(),
                2
            )
        );
        assert_eq!(
            rewritten("reloc world generate --preset street --out w"),
            ("reloc world generate --world street --out w".into(), 1)
        );
        assert_eq!(
            rewritten("reloc localize --dataset d --refine-preset indoor --out o"),
            (
                "reloc localize --dataset d --scene indoor --out o".into(),
                1
            )
        );
        // `--preset` of `train` and `run` is the training preset: kept.
        assert_eq!(
            rewritten("reloc train --preset cpu --scene-preset indoor"),
            ("reloc train --preset cpu --scene indoor".into(), 1)
        );
        assert_eq!(
            rewritten("reloc index build --dataset d --descriptor gem-weights --gem-weights w.pth --out i"),
            ("reloc index build --dataset d --gem-weights w.pth --out i".into(), 1)
        );
        assert_eq!(
            rewritten("reloc index build --dataset d --descriptor=thumbnail --out i"),
            (
                "reloc index build --dataset d --retrieval=thumbnail --out i".into(),
                1
            )
        );
        assert_eq!(
            rewritten("reloc run --preset cpu-tokens --dataset d"),
            ("reloc run --preset cpu-tokens --dataset d".into(), 0)
        );
    }

    #[test]
    fn a_positional_dataset_becomes_the_flag() {
        assert_eq!(
            rewritten("reloc analyze data/Street --out a --json"),
            (
                "reloc analyze --dataset data/Street --out a --json".into(),
                1
            )
        );
        assert_eq!(
            rewritten("reloc --skip-bad split --train 0-9 d --test 10-19 --out o"),
            (
                "reloc --skip-bad split --train 0-9 --dataset d --test 10-19 --out o".into(),
                1
            )
        );
        assert_eq!(
            rewritten("reloc index query d --index i.json --k 5"),
            (
                "reloc index query --dataset d --index i.json --k 5".into(),
                1
            )
        );
        // Today's spelling is left alone; so are other commands' words.
        for same in [
            "reloc analyze --dataset d --json",
            "reloc synth-check --depth x --dataset d",
            "reloc eval --pred a=b --gt d",
            "reloc weights fetch xfeat",
        ] {
            assert_eq!(rewritten(same), (same.into(), 0));
        }
    }
}

//! Every command's help, walked from `reloc -h` down through every subcommand: each prints its
//! usage and exits 0 (with `-h` and `--help`), and every command, argument and option in it
//! has a description (a flag without a doc comment would print a bare name).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use std::process::Command;

fn help(path: &[String], flag: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(path)
        .arg(flag)
        .output()
        .expect("run reloc");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "reloc {} {flag} exited {:?}: {}",
        path.join(" "),
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// The entries of one section (`Commands:`, `Arguments:`, `Options:`) of a short help: each
/// entry's name and its description, the bracketed `[default: …]` / `[possible values: …]`
/// left out (empty when it has no other text). An entry's line is indented at most 6 spaces
/// (`  -h, --help`, `      --flag`); where clap puts descriptions on the next lines, those are
/// indented further.
fn section(text: &str, title: &str) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        if line.ends_with(':') && !line.starts_with(' ') {
            inside = line == title;
            continue;
        }
        if !inside || line.trim().is_empty() {
            continue;
        }
        let indent = line.len() - line.trim_start().len();
        let trimmed = line.trim();
        if indent <= 6 {
            // `name  description`: the name, then two or more spaces (clap's column).
            let (name, rest) = match trimmed.find("  ") {
                Some(i) => (&trimmed[..i], trimmed[i..].trim()),
                None => (trimmed, ""),
            };
            out.push((name.to_string(), rest.to_string()));
        } else if let Some(last) = out.last_mut() {
            last.1.push(' ');
            last.1.push_str(trimmed);
        }
    }
    for entry in &mut out {
        entry.1 = without_brackets(&entry.1);
    }
    out
}

/// `text` without its `[…]` parts, trimmed.
fn without_brackets(text: &str) -> String {
    let mut depth = 0usize;
    let mut kept = String::new();
    for c in text.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            _ if depth == 0 => kept.push(c),
            _ => {}
        }
    }
    kept.trim().to_string()
}

#[test]
fn every_command_has_help_and_every_flag_a_description() {
    let mut todo: Vec<Vec<String>> = vec![Vec::new()];
    let mut seen = 0;
    while let Some(path) = todo.pop() {
        let short = help(&path, "-h");
        let long = help(&path, "--help");
        let usage = format!(
            "Usage: reloc{}",
            path.iter().map(|p| format!(" {p}")).collect::<String>()
        );
        assert!(
            short.contains(&usage),
            "`reloc {} -h` lacks `{usage}`:\n{short}",
            path.join(" ")
        );
        assert!(long.len() >= short.len(), "reloc {} --help", path.join(" "));
        for title in ["Arguments:", "Options:"] {
            for (name, description) in section(&short, title) {
                assert!(
                    !description.is_empty(),
                    "`reloc {} -h`: {name} has no description",
                    path.join(" ")
                );
            }
        }
        for (name, description) in section(&short, "Commands:") {
            if name == "help" {
                continue;
            }
            assert!(
                !description.is_empty(),
                "`reloc {} -h`: command {name} has no description",
                path.join(" ")
            );
            let mut sub = path.clone();
            sub.push(name);
            todo.push(sub);
        }
        seen += 1;
    }
    // reloc itself, its 16 commands and the subcommands of `index`, `world` and `weights`.
    assert!(seen >= 20, "walked only {seen} commands");
}

//! The test commands the documents quote name tests that exist (issue 17: every figure
//! reproducible by a command in the repository). A `cargo test ... --test T F` in the
//! README, BENCHMARKS.md, ARCHITECTURE.md, `docs/` or a source comment must name a test
//! program `T` (`tests/T.rs` or `tests/T/main.rs`) and, where it gives a filter `F`, a test
//! whose path (`module::function`) contains it. A rename that leaves a quoted command
//! matching nothing fails here, with the file and the command.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn files_under(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            files_under(&path, ext, out);
        } else if path.extension().is_some_and(|e| e == ext) {
            out.push(path);
        }
    }
}

/// The text with each line break (and a comment marker after it) read as one space, so
/// that a command wrapped over lines reads whole.
fn flattened(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let line = line.trim_start();
        let line = ["//!", "///", "//"]
            .iter()
            .find_map(|m| line.strip_prefix(m))
            .unwrap_or(line);
        out.push_str(line.trim());
        out.push(' ');
    }
    out
}

/// Each `(program, filter)` of a `cargo test` command: from `cargo test` to the end of its
/// code span (the next backtick).
fn quoted_commands(text: &str) -> Vec<(String, Option<String>)> {
    let mut found = vec![];
    for (at, _) in text.match_indices("cargo test") {
        let span = &text[at..];
        let span = &span[..span.find('`').unwrap_or(span.len())];
        let words: Vec<&str> = span.split_whitespace().collect();
        for (i, w) in words.iter().enumerate() {
            if *w == "--test" {
                let Some(program) = words.get(i + 1) else {
                    continue;
                };
                let filter = words
                    .get(i + 2)
                    .filter(|f| !f.starts_with('-'))
                    .map(|f| f.to_string());
                // A placeholder (`<name>::`, `T`) is no command.
                let placeholder = |w: &str| {
                    w.contains('<') || !w.chars().all(|c| c.is_ascii_lowercase() || c == '_')
                };
                if placeholder(program) || filter.as_deref().is_some_and(|f| f.contains('<')) {
                    continue;
                }
                found.push((program.to_string(), filter));
            }
        }
    }
    found
}

/// The test paths of program `name`: `module::function` for every `fn` in a directory
/// program's modules, `function` for a single-file program.
fn test_paths(name: &str) -> Option<Vec<String>> {
    let tests = root().join("tests");
    let fns = |path: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(path).unwrap();
        text.split("fn ")
            .skip(1)
            .filter_map(|rest| {
                let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_'))?;
                (end > 0).then(|| rest[..end].to_string())
            })
            .collect()
    };
    let file = tests.join(format!("{name}.rs"));
    if file.is_file() {
        return Some(fns(&file));
    }
    let dir = tests.join(name);
    if !dir.join("main.rs").is_file() {
        return None;
    }
    let mut paths = vec![];
    let mut modules = vec![];
    files_under(&dir, "rs", &mut modules);
    for m in modules {
        let module = m.file_stem().unwrap().to_string_lossy().to_string();
        paths.extend(fns(&m).into_iter().map(|f| format!("{module}::{f}")));
    }
    Some(paths)
}

#[test]
fn every_quoted_test_command_names_a_test_that_exists() {
    let root = root();
    let mut files: Vec<PathBuf> = ["README.md", "BENCHMARKS.md", "ARCHITECTURE.md"]
        .iter()
        .map(|f| root.join(f))
        .collect();
    files_under(&root.join("docs"), "md", &mut files);
    files_under(&root.join("src"), "rs", &mut files);
    files_under(&root.join("tests"), "rs", &mut files);
    let mut wrong = vec![];
    let mut checked = 0;
    for file in &files {
        let text = flattened(&std::fs::read_to_string(file).unwrap());
        for (program, filter) in quoted_commands(&text) {
            checked += 1;
            let shown = file.strip_prefix(&root).unwrap().display();
            let Some(paths) = test_paths(&program) else {
                wrong.push(format!("{shown}: no test program `{program}`"));
                continue;
            };
            if let Some(f) = filter
                && !paths.iter().any(|p| p.contains(f.as_str()))
            {
                wrong.push(format!("{shown}: `--test {program} {f}` matches no test"));
            }
        }
    }
    println!("{checked} quoted test commands checked");
    assert!(
        checked >= 20,
        "only {checked} commands found: the parser broke"
    );
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

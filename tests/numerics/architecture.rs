//! ARCHITECTURE.md's invariants between modules, checked on the source: which module may
//! name which, and which know IO, threads, HTTP, SQLite or JSON. A `use` (or a path) that
//! breaks one fails here with the file and line.

use std::path::{Path, PathBuf};

/// The crate's top-level modules each module may name (besides itself).
const MAY_USE: &[(&str, &[&str])] = &[
    ("model", &[]),
    ("sample", &[]),
    ("sensors", &["model", "sample"]),
    ("lti", &["model"]),
    ("sim", &["model", "sample"]),
    // `observer::feedback` closes the simulated loop through `sim::FeedbackSource`; nothing
    // else of the simulator.
    ("observer", &["model", "sample", "sensors", "lti", "sim"]),
    ("ident", &["model", "sample", "sensors", "lti"]),
    (
        "pipeline",
        &["model", "sample", "sensors", "lti", "observer", "ident"],
    ),
    (
        "report",
        &[
            "model", "sample", "sensors", "lti", "observer", "ident", "pipeline", "sim",
            "exchange", "Sample",
        ],
    ),
];

/// What no numeric module may name: IO, threads, async, HTTP, SQLite, JSON.
const FORBIDDEN: &[&str] = &[
    "tokio",
    "axum",
    "hyper",
    "rusqlite",
    "serde_json",
    "reqwest",
    "std::fs",
    "std::net",
    "std::io",
    "std::thread",
    "std::process",
    "std::sync::Mutex",
    "std::sync::mpsc",
    "println!",
    "eprintln!",
];

/// The one exception, written in ARCHITECTURE.md: a scenario file is read and parsed behind
/// `Scenario::from_path`.
const EXCEPTIONS: &[(&str, &str)] = &[
    ("src/sim/scenario/mod.rs", "std::fs"),
    ("src/sim/scenario/mod.rs", "std::io"),
    ("src/sim/scenario/mod.rs", "serde_json"),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The module's files: `src/<m>.rs` or everything under `src/<m>/`.
fn files_of(module: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    let dir = root.join(module);
    if dir.is_dir() {
        rust_files(&dir, &mut files);
    }
    let file = root.join(format!("{module}.rs"));
    if file.is_file() {
        files.push(file);
    }
    assert!(!files.is_empty(), "no source for module {module}");
    files
}

/// The code of a line: comments and doc comments dropped (they may name anything).
fn code(line: &str) -> &str {
    match line.find("//") {
        Some(i) => &line[..i],
        None => line,
    }
}

/// The crate modules a line names, as `crate::<m>`.
fn crate_paths(line: &str) -> Vec<&str> {
    code(line)
        .match_indices("crate::")
        .map(|(i, _)| {
            let rest = &line[i + "crate::".len()..];
            let end = rest
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            &rest[..end]
        })
        .collect()
}

#[test]
fn numeric_modules_name_only_the_modules_below_them() {
    let mut broken = Vec::new();
    for (module, allowed) in MAY_USE {
        for file in files_of(module) {
            let text = std::fs::read_to_string(&file).unwrap();
            for (n, line) in text.lines().enumerate() {
                for used in crate_paths(line) {
                    if used != *module && !allowed.contains(&used) {
                        broken.push(format!(
                            "{}:{}: `{module}` names `crate::{used}`",
                            file.display(),
                            n + 1
                        ));
                    }
                }
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

#[test]
fn observer_uses_only_the_feedback_seam_of_the_simulator() {
    let mut broken = Vec::new();
    for file in files_of("observer") {
        let text = std::fs::read_to_string(&file).unwrap();
        for (n, line) in text.lines().enumerate() {
            let line = code(line);
            if let Some(i) = line.find("crate::sim") {
                let rest = &line[i..];
                let ok = rest.starts_with("crate::sim::{Feedback, FeedbackSource}")
                    || rest.starts_with("crate::sim::FeedbackSource")
                    || rest.starts_with("crate::sim::Feedback");
                if !ok {
                    broken.push(format!("{}:{}: {}", file.display(), n + 1, line.trim()));
                }
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

#[test]
fn numeric_modules_do_no_io_and_know_no_http_sqlite_or_json() {
    let mut broken = Vec::new();
    for (module, _) in MAY_USE {
        for file in files_of(module) {
            let rel = file
                .strip_prefix(env!("CARGO_MANIFEST_DIR"))
                .unwrap()
                .to_string_lossy()
                .trim_start_matches('/')
                .to_string();
            let text = std::fs::read_to_string(&file).unwrap();
            // Unit tests inside a file may print and read what they like.
            let text = text.split("#[cfg(test)]").next().unwrap();
            for (n, line) in text.lines().enumerate() {
                for word in FORBIDDEN {
                    if code(line).contains(word) && !EXCEPTIONS.contains(&(rel.as_str(), *word)) {
                        broken.push(format!("{rel}:{}: names `{word}`", n + 1));
                    }
                }
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

#[test]
fn the_checker_sees_a_forbidden_path() {
    // The checks above would pass on nothing: make sure the parsing finds what it should.
    assert_eq!(
        crate_paths("use crate::observer::{ObserverSet, TcpObserver}; // crate::service"),
        ["observer"]
    );
    assert_eq!(code("let x = 1; // tokio"), "let x = 1; ");
    assert!(files_of("pipeline").len() > 1);
}

//! The Python client (`clients/python`, package `flexid-client`) runs its own tests
//! (`clients/python/tests`, pytest) against this build's `flexid` binary: `flexid serve` on
//! a free loopback port with a temporary store, fed samples that `flexid simulate` made.
//!
//! The interpreter is `$FLEXID_PYTHON` (default `python3`) with `flexid_client`, numpy,
//! pandas and pytest installed (`pip install ./clients/python[test]`). `.ci/run` makes that
//! venv and sets `FLEXID_PYTHON_TEST=1`, which makes a missing interpreter, a missing or
//! stale package, or any skipped Python test a failure; without it a machine lacking them
//! skips and says why.

use std::path::{Path, PathBuf};
use std::process::Command;

fn skip_or_fail(required: bool, why: &str) {
    assert!(!required, "FLEXID_PYTHON_TEST=1 but {why}");
    println!(
        "SKIPPED: {why} (pip install ./clients/python[test] into a venv and set FLEXID_PYTHON, or run .ci/run)"
    );
}

/// The `.py` files of the package's source that differ from (or are missing in) the
/// installed package at `installed`.
fn stale(source: &Path, installed: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(source).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "py") {
            let there = installed.join(p.file_name().unwrap());
            if std::fs::read(&p).ok() != std::fs::read(&there).ok() {
                out.push(p);
            }
        }
    }
    out
}

#[test]
fn the_python_client_passes_its_tests_against_the_real_server() {
    let required = std::env::var("FLEXID_PYTHON_TEST").is_ok_and(|v| v == "1");
    let python = std::env::var("FLEXID_PYTHON").unwrap_or_else(|_| "python3".into());
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let client = root.join("clients/python");
    let probe = Command::new(&python)
        .args([
            "-c",
            "import flexid_client, numpy, pandas, pytest, os; print(os.path.dirname(flexid_client.__file__))",
        ])
        .current_dir(std::env::temp_dir()) // not the source tree: the installed package
        .output();
    let installed = match probe {
        Ok(o) if o.status.success() => PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()),
        Ok(o) => {
            return skip_or_fail(
                required,
                &format!(
                    "{python} lacks flexid_client, numpy, pandas or pytest ({})",
                    String::from_utf8_lossy(&o.stderr)
                        .lines()
                        .last()
                        .unwrap_or("")
                        .trim()
                ),
            );
        }
        Err(e) => return skip_or_fail(required, &format!("no Python ({python}: {e})")),
    };
    let differ = stale(&client.join("src/flexid_client"), &installed);
    if !differ.is_empty() {
        return skip_or_fail(
            required,
            &format!(
                "the installed flexid_client ({}) is not this tree's ({differ:?} differ)",
                installed.display()
            ),
        );
    }
    let out = Command::new(&python)
        .args([
            "-m",
            "pytest",
            "-q",
            "-rs",
            "-p",
            "no:cacheprovider",
            "tests",
        ])
        .current_dir(&client)
        .env("FLEXID_BIN", env!("CARGO_BIN_EXE_flexid"))
        .env("FLEXID_PYTHON_TEST", "1")
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .expect("run pytest");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    // pytest exits 0 only when tests ran and passed (5: none collected).
    assert!(
        out.status.success(),
        "the Python client's tests failed: {}",
        out.status
    );
    let summary = stdout.lines().last().unwrap_or("");
    assert!(summary.contains(" passed"), "no test passed: {summary}");
    assert!(
        !summary.contains("skipped"),
        "a Python test was skipped: {summary}"
    );
}

//! `api/openapi.yaml` as a document: valid OpenAPI 3.1 by `openapi-spec-validator`, every
//! shape written out and closed, and the schema check (`tests/common/openapi.rs`, the
//! `jsonschema` crate) refusing what the document does not say. `tests/service/service.rs` checks
//! the real answers of every route against it.

use crate::common;

use common::openapi;
use serde_json::json;
use std::process::Command;

/// The environment variable that names a Python with `openapi-spec-validator` installed
/// (`.ci/run` sets it to its venv's); with it the check must run, without it a Python on
/// the PATH that has the package is used, else the check is skipped and says why.
const PYTHON_VAR: &str = "FLEXID_OPENAPI_PYTHON";

#[test]
fn openapi_spec_validator_accepts_the_document() {
    let required = std::env::var(PYTHON_VAR).ok();
    let python = required.clone().unwrap_or_else(|| "python3".into());
    let has_it = Command::new(&python)
        .args(["-c", "import openapi_spec_validator"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_it {
        assert!(
            required.is_none(),
            "{PYTHON_VAR}={python}: that Python cannot import openapi_spec_validator"
        );
        println!(
            "SKIPPED: openapi-spec-validator is not installed for {python} \
             (pip install openapi-spec-validator, or set {PYTHON_VAR} to a Python that has it; \
             .ci/run does); the Rust schema checks still run"
        );
        return;
    }
    let out = Command::new(&python)
        .args(["-m", "openapi_spec_validator", "api/openapi.yaml"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout) + String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "openapi-spec-validator: {text}");
    assert!(text.contains("OK"), "{text}");
    // It refuses a broken document (the check can fail): the unquoted `[s]}` in a flow
    // mapping that once made the file invalid YAML.
    let dir = std::env::temp_dir().join(format!("flexid-openapi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let broken = dir.join("broken.yaml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/api/openapi.yaml"))
        .unwrap()
        .replacen(
            "openapi: 3.1.0",
            "openapi: 3.1.0\nx-bad: {description: t [s]}}",
            1,
        );
    std::fs::write(&broken, text).unwrap();
    let out = Command::new(&python)
        .args(["-m", "openapi_spec_validator"])
        .arg(&broken)
        .output()
        .unwrap();
    assert!(!out.status.success(), "a broken document passed");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn every_shape_is_written_out_and_closed() {
    let doc = openapi::document();
    assert_eq!(doc["openapi"].as_str().map(|v| &v[..4]), Some("3.1."));
    let mut bare = vec![];
    openapi::bare_objects(&doc, "", &mut bare);
    assert!(bare.is_empty(), "objects without properties: {bare:?}");
    let mut open = vec![];
    openapi::open_objects(&doc, "", &mut open);
    assert!(
        open.is_empty(),
        "objects that let undocumented fields through: {open:?}"
    );
}

#[test]
fn the_schema_checker_refuses_what_the_document_does_not_say() {
    let doc = openapi::document();
    let params = openapi::schema(&doc, "Params");
    let good = json!({"wn_rad_s": 250.0, "fn_hz": 39.8, "xi": 0.05, "m1_kg": 40.0, "mu": 0.8});
    assert_eq!(openapi::check(&doc, params, &good, "p"), Ok(()));
    let mut extra = good.clone();
    extra["q"] = json!(1);
    let mut missing = good.clone();
    missing.as_object_mut().unwrap().remove("xi");
    let mut wrong = good.clone();
    wrong["xi"] = json!("0.05");
    for bad in [extra, missing, wrong, json!([good])] {
        assert!(openapi::check(&doc, params, &bad, "p").is_err(), "{bad}");
    }
    // Through a $ref, a oneOf and items.
    let health = openapi::schema(&doc, "Health");
    let stuck =
        json!([{"issue": "stuck", "channel": "ddy", "since_t": 1.0, "samples": 10, "detail": "d"}]);
    assert_eq!(openapi::check(&doc, health, &stuck, "h"), Ok(()));
    let odd = json!([{"issue": "stuck", "channel": "ddy", "since_t": 1.0, "detail": "d"}]);
    assert!(openapi::check(&doc, health, &odd, "h").is_err());
    let integer = openapi::schema(&doc, "Ingested");
    let mut answer = json!({"accepted": 1, "samples": 1, "snapshot_samples": 0, "gaps_bridged": 0, "restarts": 0, "swaps": 0});
    assert_eq!(openapi::check(&doc, integer, &answer, "a"), Ok(()));
    answer["samples"] = json!(1.5);
    assert!(openapi::check(&doc, integer, &answer, "a").is_err());
}

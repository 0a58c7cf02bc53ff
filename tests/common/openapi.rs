//! `api/openapi.yaml`, parsed, and JSON values checked against its schemas by the
//! `jsonschema` crate (JSON Schema 2020-12, the dialect of OpenAPI 3.1).

use serde_json::Value;

/// The document.
pub fn document() -> Value {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/api/openapi.yaml")).unwrap();
    serde_yaml_ng::from_str(&text).expect("api/openapi.yaml is valid YAML")
}

/// `#/components/schemas/{name}`.
pub fn schema<'a>(doc: &'a Value, name: &str) -> &'a Value {
    doc.pointer(&format!("/components/schemas/{name}"))
        .unwrap_or_else(|| panic!("no schema {name}"))
}

/// The JSON schema of the `status` answer of `method path`.
pub fn response<'a>(doc: &'a Value, method: &str, path: &str, status: &str) -> &'a Value {
    let key = path.replace('~', "~0").replace('/', "~1");
    let mut r = doc
        .pointer(&format!("/paths/{key}/{method}/responses/{status}"))
        .unwrap_or_else(|| panic!("{method} {path}: no {status} answer documented"));
    if let Some(Value::String(to)) = r.get("$ref") {
        r = resolve(doc, to);
    }
    r.pointer("/content/application~1json/schema")
        .unwrap_or_else(|| panic!("{method} {path} {status}: no JSON schema"))
}

fn resolve<'a>(doc: &'a Value, to: &str) -> &'a Value {
    doc.pointer(to.strip_prefix('#').expect("a local $ref"))
        .unwrap_or_else(|| panic!("$ref {to} leads nowhere"))
}

/// Checks `v` against `schema` (a schema of `doc`, whose `$ref`s point into
/// `doc`'s `components`) with a real JSON Schema 2020-12 validator (the `jsonschema`
/// crate: OpenAPI 3.1's dialect; its own keywords such as `example` are annotations).
/// Undocumented fields are refused by the document itself: every object schema in it says
/// `additionalProperties: false` ([`open_objects`] holds it to that). Every error, each
/// named by its JSON path under `at`.
pub fn check(doc: &Value, schema: &Value, v: &Value, at: &str) -> Result<(), String> {
    let mut root = match schema {
        Value::Object(m) => m.clone(),
        other => panic!("{at}: a schema is an object, not {other}"),
    };
    root.insert("components".into(), doc["components"].clone());
    let validator = jsonschema::draft202012::new(&Value::Object(root))
        .unwrap_or_else(|e| panic!("{at}: the schema does not compile: {e}"));
    let errors: Vec<String> = validator
        .iter_errors(v)
        .map(|e| format!("{at}{}: {e}", e.instance_path()))
        .collect();
    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors.join("; "))
    }
}

/// Every object schema in `v` (the whole document, say) that has `properties` but does
/// not say `additionalProperties: false`: where a field the document does not name would
/// pass. Their JSON paths.
pub fn open_objects(v: &Value, at: &str, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            if m.contains_key("properties")
                && m.get("additionalProperties") != Some(&Value::Bool(false))
            {
                out.push(at.to_string());
            }
            for (k, x) in m {
                open_objects(x, &format!("{at}/{k}"), out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                open_objects(x, &format!("{at}/{i}"), out);
            }
        }
        _ => {}
    }
}

/// Every schema in `v` (the whole document, say) that says `type: object` without
/// `properties`: what the document leaves unwritten. Their JSON paths.
pub fn bare_objects(v: &Value, at: &str, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            if m.get("type") == Some(&Value::String("object".into()))
                && !m.contains_key("properties")
            {
                out.push(at.to_string());
            }
            for (k, x) in m {
                bare_objects(x, &format!("{at}/{k}"), out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                bare_objects(x, &format!("{at}/{i}"), out);
            }
        }
        _ => {}
    }
}

//! `api/openapi.yaml`, parsed, and a small checker of JSON values against its schemas:
//! `$ref`, `type` (one or several), `const`, `enum`, `oneOf`, `required`, `properties`
//! (every field of an object must be documented), `items`.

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

fn has_type(v: &Value, t: &str) -> bool {
    match t {
        "null" => v.is_null(),
        "boolean" => v.is_boolean(),
        "string" => v.is_string(),
        "integer" => v.is_u64() || v.is_i64(),
        "number" => v.is_number(),
        "array" => v.is_array(),
        "object" => v.is_object(),
        other => panic!("unknown type {other}"),
    }
}

/// Checks `v` against `schema`; the first mismatch, named by its JSON path (`at`).
pub fn check(doc: &Value, schema: &Value, v: &Value, at: &str) -> Result<(), String> {
    if let Some(Value::String(to)) = schema.get("$ref") {
        return check(doc, resolve(doc, to), v, at);
    }
    match schema.get("type") {
        Some(Value::String(t)) if !has_type(v, t) => {
            return Err(format!("{at}: {v} is not of type {t}"));
        }
        Some(Value::Array(ts)) if !ts.iter().any(|t| has_type(v, t.as_str().unwrap())) => {
            return Err(format!("{at}: {v} is none of the types {ts:?}"));
        }
        _ => {}
    }
    if let Some(c) = schema.get("const")
        && c != v
    {
        return Err(format!("{at}: {v} is not {c}"));
    }
    if let Some(Value::Array(e)) = schema.get("enum")
        && !e.contains(v)
    {
        return Err(format!("{at}: {v} is not one of {e:?}"));
    }
    if let Some(Value::Array(alternatives)) = schema.get("oneOf") {
        let fits: Vec<Result<(), String>> =
            alternatives.iter().map(|s| check(doc, s, v, at)).collect();
        let n = fits.iter().filter(|r| r.is_ok()).count();
        if n != 1 {
            return Err(format!(
                "{at}: {v} fits {n} of the oneOf alternatives, not 1: {:?}",
                fits.into_iter().filter_map(Result::err).collect::<Vec<_>>()
            ));
        }
    }
    if let (Some(props), Value::Object(fields)) = (schema.get("properties"), v) {
        let props = props.as_object().unwrap();
        for r in schema["required"].as_array().into_iter().flatten() {
            let r = r.as_str().unwrap();
            if !fields.contains_key(r) {
                return Err(format!("{at}: required field '{r}' missing in {v}"));
            }
        }
        for (k, field) in fields {
            let Some(s) = props.get(k) else {
                return Err(format!("{at}: field '{k}' is not documented"));
            };
            check(doc, s, field, &format!("{at}.{k}"))?;
        }
    }
    if let (Some(items), Value::Array(elements)) = (schema.get("items"), v) {
        for (i, e) in elements.iter().enumerate() {
            check(doc, items, e, &format!("{at}[{i}]"))?;
        }
    }
    Ok(())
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

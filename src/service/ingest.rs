//! Parsing sample bodies: JSON arrays, NDJSON, CSV with a header, and packed little-endian
//! f64 records. Parsers are incremental (fed chunks as they arrive) so that a body is
//! never held whole; each yields samples or an error naming the record.

use super::error::{ApiError, ErrorCode};
use crate::sample::Sample;
use serde::Deserialize;

/// One record on the wire (JSON and NDJSON).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WireSample {
    t: f64,
    u: f64,
    f: f64,
    #[serde(default)]
    ddy: Option<f64>,
    #[serde(default)]
    y: Option<f64>,
}

impl From<WireSample> for Sample {
    fn from(w: WireSample) -> Self {
        Sample {
            t: w.t,
            u: w.u,
            f: w.f,
            ddy: w.ddy,
            y: w.y,
        }
    }
}

/// The body formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `application/json`: an array of records, all or nothing.
    Json,
    /// `application/x-ndjson`: one record per line, a stream.
    Ndjson,
    /// `text/csv`: header `t,u,f,ddy[,y]` in any order, all or nothing.
    Csv,
    /// `application/octet-stream`: packed little-endian f64 records, the fields named by
    /// the `X-Flexid-Fields` header (default `t,u,f,ddy`), a stream.
    Binary,
}

impl Format {
    /// The format for a content type.
    pub fn from_content_type(ct: &str) -> Option<Self> {
        let base = ct
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_ascii_lowercase();
        match base.as_str() {
            "application/json" => Some(Self::Json),
            "application/x-ndjson" | "application/ndjson" => Some(Self::Ndjson),
            "text/csv" => Some(Self::Csv),
            "application/octet-stream" => Some(Self::Binary),
            _ => None,
        }
    }

    /// Whether the format is all or nothing (as opposed to a stream).
    pub fn is_batch(self) -> bool {
        matches!(self, Self::Json | Self::Csv)
    }
}

const COLUMNS: [&str; 5] = ["t", "u", "f", "ddy", "y"];

/// Maps named fields to the five sample fields.
fn columns(names: &[&str], what: &str) -> Result<[Option<usize>; 5], ApiError> {
    let mut index = [None; 5];
    for (i, name) in names.iter().enumerate() {
        let name = name.trim();
        match COLUMNS.iter().position(|&c| c == name) {
            Some(c) if index[c].is_some() => {
                return Err(ApiError::bad_request(format!(
                    "{what}: column '{name}' appears twice"
                )));
            }
            Some(c) => index[c] = Some(i),
            None => {
                return Err(ApiError::bad_request(format!(
                    "{what}: unknown column '{name}' (known: t,u,f,ddy,y)"
                )));
            }
        }
    }
    for c in 0..3 {
        if index[c].is_none() {
            return Err(ApiError::bad_request(format!(
                "{what}: missing column '{}'",
                COLUMNS[c]
            )));
        }
    }
    Ok(index)
}

/// An incremental parser.
pub struct Parser {
    format: Format,
    /// Bytes of an incomplete line or record.
    pending: Vec<u8>,
    /// CSV header or binary field map.
    index: Option<[Option<usize>; 5]>,
    fields: usize,
    records: usize,
    /// Where an incremental scan of a JSON array stands.
    json: JsonScan,
}

/// An incremental scan of a JSON array of flat objects: each element is cut out by
/// tracking braces and strings, then parsed alone, so the body is never held whole.
#[derive(Default)]
struct JsonScan {
    started: bool,
    ended: bool,
    depth: u32,
    in_string: bool,
    escape: bool,
    element: Vec<u8>,
}

/// Largest JSON element [bytes] (a record is some 100).
const MAX_ELEMENT: usize = 64 << 10;

/// 400 `malformed_record`, naming the record.
fn malformed_record(index: usize, detail: String) -> ApiError {
    ApiError::new(ErrorCode::MalformedRecord, detail).at(index)
}

fn malformed_body(detail: impl Into<String>) -> ApiError {
    ApiError::new(ErrorCode::MalformedBody, detail)
}

fn sample_from(values: &[f64], index: &[Option<usize>; 5]) -> Sample {
    let get = |c: usize| index[c].map(|i| values[i]);
    Sample {
        t: get(0).unwrap_or(f64::NAN),
        u: get(1).unwrap_or(f64::NAN),
        f: get(2).unwrap_or(f64::NAN),
        ddy: get(3),
        y: get(4),
    }
}

impl Parser {
    /// A parser for `format`; `fields` is the binary field list (`X-Flexid-Fields`).
    pub fn new(format: Format, fields: Option<&str>) -> Result<Self, ApiError> {
        let mut p = Self {
            format,
            pending: Vec::new(),
            index: None,
            fields: 0,
            records: 0,
            json: JsonScan::default(),
        };
        if format == Format::Binary {
            let names: Vec<&str> = fields.unwrap_or("t,u,f,ddy").split(',').collect();
            p.index = Some(columns(&names, "X-Flexid-Fields")?);
            p.fields = names.len();
        }
        Ok(p)
    }

    /// Records parsed so far.
    pub fn records(&self) -> usize {
        self.records
    }

    /// Feeds a chunk; parsed samples are appended to `out`.
    pub fn feed(&mut self, chunk: &[u8], out: &mut Vec<Sample>) -> Result<(), ApiError> {
        match self.format {
            Format::Json => self.scan_json(chunk, out),
            Format::Binary => {
                self.pending.extend_from_slice(chunk);
                let size = 8 * self.fields;
                let whole = self.pending.len() / size * size;
                let index = self.index.expect("binary field map");
                let mut values = vec![0.0; self.fields];
                for rec in self.pending[..whole].chunks_exact(size) {
                    for (v, b) in values.iter_mut().zip(rec.chunks_exact(8)) {
                        *v = f64::from_le_bytes(b.try_into().expect("8 bytes"));
                    }
                    out.push(sample_from(&values, &index));
                    self.records += 1;
                }
                self.pending.drain(..whole);
                Ok(())
            }
            Format::Ndjson | Format::Csv => {
                self.pending.extend_from_slice(chunk);
                let Some(last_newline) = self.pending.iter().rposition(|&b| b == b'\n') else {
                    return Ok(());
                };
                let complete: Vec<u8> = self.pending.drain(..=last_newline).collect();
                for line in complete.split(|&b| b == b'\n') {
                    self.line(line, out)?;
                }
                Ok(())
            }
        }
    }

    fn scan_json(&mut self, chunk: &[u8], out: &mut Vec<Sample>) -> Result<(), ApiError> {
        for &b in chunk {
            let j = &mut self.json;
            if j.ended {
                if !b.is_ascii_whitespace() {
                    return Err(malformed_body("JSON body: text after the array"));
                }
                continue;
            }
            if !j.started {
                match b {
                    b'[' => j.started = true,
                    _ if b.is_ascii_whitespace() => {}
                    _ => {
                        return Err(malformed_body(
                            "JSON body: expected an array of {t,u,f,ddy?,y?}",
                        ));
                    }
                }
                continue;
            }
            if j.depth == 0 {
                match b {
                    b'{' => {
                        j.depth = 1;
                        j.element.clear();
                        j.element.push(b);
                    }
                    b']' => j.ended = true,
                    b',' => {}
                    _ if b.is_ascii_whitespace() => {}
                    _ => {
                        return Err(malformed_record(
                            self.records,
                            format!(
                                "record {}: expected an object {{t,u,f,ddy?,y?}}",
                                self.records
                            ),
                        ));
                    }
                }
                continue;
            }
            j.element.push(b);
            if j.element.len() > MAX_ELEMENT {
                return Err(malformed_body(format!(
                    "record {}: longer than {MAX_ELEMENT} bytes",
                    self.records
                ))
                .at(self.records));
            }
            if j.in_string {
                if j.escape {
                    j.escape = false;
                } else if b == b'\\' {
                    j.escape = true;
                } else if b == b'"' {
                    j.in_string = false;
                }
                continue;
            }
            match b {
                b'"' => j.in_string = true,
                b'{' | b'[' => j.depth += 1,
                b'}' | b']' => {
                    j.depth -= 1;
                    if j.depth == 0 {
                        let w: WireSample = serde_json::from_slice(&j.element).map_err(|e| {
                            malformed_record(self.records, format!("record {}: {e}", self.records))
                        })?;
                        out.push(w.into());
                        self.records += 1;
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn line(&mut self, line: &[u8], out: &mut Vec<Sample>) -> Result<(), ApiError> {
        let text = std::str::from_utf8(line)
            .map_err(|_| ApiError::bad_request("body is not UTF-8").at(self.records))?
            .trim();
        if text.is_empty() {
            return Ok(());
        }
        match self.format {
            Format::Ndjson => {
                let w: WireSample = serde_json::from_str(text).map_err(|e| {
                    malformed_record(self.records, format!("record {}: {e}", self.records))
                })?;
                out.push(w.into());
                self.records += 1;
            }
            Format::Csv => match self.index {
                None => {
                    let names: Vec<&str> = text.split(',').collect();
                    self.index = Some(columns(&names, "CSV header")?);
                    self.fields = names.len();
                }
                Some(index) => {
                    let cells: Vec<&str> = text.split(',').collect();
                    if cells.len() != self.fields {
                        return Err(malformed_record(
                            self.records,
                            format!(
                                "record {}: {} fields, the header has {}",
                                self.records,
                                cells.len(),
                                self.fields
                            ),
                        ));
                    }
                    let mut values = vec![f64::NAN; self.fields];
                    for (i, c) in cells.iter().enumerate() {
                        let c = c.trim();
                        let optional = index[3] == Some(i) || index[4] == Some(i);
                        values[i] = if c.is_empty() && optional {
                            f64::NAN
                        } else {
                            c.parse().map_err(|_| {
                                malformed_record(
                                    self.records,
                                    format!(
                                        "record {}: '{}' is not a number",
                                        self.records,
                                        c.chars().take(32).collect::<String>()
                                    ),
                                )
                            })?
                        };
                    }
                    let mut s = sample_from(&values, &index);
                    // An empty optional field is a missing value, not NaN.
                    if index[3].is_some_and(|i| cells[i].trim().is_empty()) {
                        s.ddy = None;
                    }
                    if index[4].is_some_and(|i| cells[i].trim().is_empty()) {
                        s.y = None;
                    }
                    out.push(s);
                    self.records += 1;
                }
            },
            _ => unreachable!("only line formats"),
        }
        Ok(())
    }

    /// The end of the body: what is left must be complete.
    pub fn finish(&mut self, out: &mut Vec<Sample>) -> Result<(), ApiError> {
        match self.format {
            Format::Json => {
                let j = &self.json;
                if !j.started {
                    Err(malformed_body(
                        "JSON body: expected an array of {t,u,f,ddy?,y?}",
                    ))
                } else if !j.ended {
                    Err(malformed_body(format!(
                        "JSON body: the array is not closed (after {} records)",
                        self.records
                    )))
                } else {
                    Ok(())
                }
            }
            Format::Binary => {
                if self.pending.is_empty() {
                    Ok(())
                } else {
                    Err(malformed_record(
                        self.records,
                        format!(
                            "binary body ends inside a record ({} stray bytes; a record is {} bytes)",
                            self.pending.len(),
                            8 * self.fields
                        ),
                    ))
                }
            }
            Format::Ndjson | Format::Csv => {
                let rest = std::mem::take(&mut self.pending);
                self.line(&rest, out)?;
                if self.format == Format::Csv && self.index.is_none() {
                    return Err(ApiError::bad_request("CSV body without a header line"));
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_in_chunks(format: Format, body: &[u8], chunk: usize) -> Result<Vec<Sample>, ApiError> {
        let mut p = Parser::new(format, None)?;
        let mut out = Vec::new();
        for c in body.chunks(chunk) {
            p.feed(c, &mut out)?;
        }
        p.finish(&mut out)?;
        Ok(out)
    }

    #[test]
    fn every_format_parses_the_same_whatever_the_chunking() {
        let json = br#" [ {"t": 0.0, "u": 1e-3, "f": -2.5, "ddy": 0.25},
            {"y": 0.5, "t": 1e-4, "u": 2e-3, "f": 3} ] "#;
        let ndjson = b"{\"t\":0.0,\"u\":1e-3,\"f\":-2.5,\"ddy\":0.25}\n{\"t\":1e-4,\"u\":2e-3,\"f\":3,\"y\":0.5}";
        let csv = b"f,t,u,ddy,y\n-2.5,0.0,1e-3,0.25,\n3,1e-4,2e-3,,0.5\n";
        let want = vec![
            Sample {
                t: 0.0,
                u: 1e-3,
                f: -2.5,
                ddy: Some(0.25),
                y: None,
            },
            Sample {
                t: 1e-4,
                u: 2e-3,
                f: 3.0,
                ddy: None,
                y: Some(0.5),
            },
        ];
        for chunk in [1, 2, 3, 7, 1000] {
            assert_eq!(
                parse_in_chunks(Format::Json, json, chunk).unwrap(),
                want,
                "json/{chunk}"
            );
            assert_eq!(
                parse_in_chunks(Format::Ndjson, ndjson, chunk).unwrap(),
                want,
                "ndjson/{chunk}"
            );
            assert_eq!(
                parse_in_chunks(Format::Csv, csv, chunk).unwrap(),
                want,
                "csv/{chunk}"
            );
        }
        let bin: Vec<u8> = [0.0f64, 1e-3, -2.5, 0.25]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        for chunk in [1, 5, 32] {
            assert_eq!(
                parse_in_chunks(Format::Binary, &bin, chunk).unwrap(),
                vec![Sample {
                    ddy: Some(0.25),
                    ..want[0]
                }]
            );
        }
    }

    #[test]
    fn malformed_bodies_name_the_record() {
        let e = parse_in_chunks(
            Format::Json,
            br#"[{"t":0,"u":0,"f":0},{"t":"x","u":0,"f":0}]"#,
            4,
        )
        .unwrap_err();
        assert_eq!((e.error.as_str(), e.index), ("malformed_record", Some(1)));
        let e = parse_in_chunks(Format::Json, br#"[{"t":0,"u":0,"f":0}, 3]"#, 4).unwrap_err();
        assert_eq!((e.error.as_str(), e.index), ("malformed_record", Some(1)));
        let e = parse_in_chunks(Format::Json, br#"[{"t":0,"u":0,"f":0}"#, 4).unwrap_err();
        assert_eq!(e.error.as_str(), "malformed_body");
        let e = parse_in_chunks(Format::Csv, b"t,u,f\n0,0,0\n1,2\n", 3).unwrap_err();
        assert_eq!((e.error.as_str(), e.index), ("malformed_record", Some(1)));
        let e = parse_in_chunks(Format::Binary, &[0u8; 12], 5).unwrap_err();
        assert_eq!((e.error.as_str(), e.index), ("malformed_record", Some(0)));
    }
}

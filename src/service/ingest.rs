//! Parsing sample bodies: JSON arrays, NDJSON, CSV with a header, and packed little-endian
//! f64 records. Parsers are incremental (fed chunks as they arrive) so that a body is
//! never held whole; each yields samples or a [`ParseError`] naming the record.
//!
//! CSV is read by [`crate::exchange::CsvReader`], the reader the command line uses too
//! (header by name in any case, unknown columns ignored with a note, `,` `;` or tab,
//! decimal commas, NaN and infinities refused). [`BodyParser`] knows nothing of HTTP;
//! [`Parser`] is the same parser answering [`ApiError`]s, the conversion being
//! `From<ParseError> for ApiError` (the wire codes: `bad_request`, `malformed_record`,
//! `malformed_body`, 422 `non_finite`).

use super::error::{ApiError, ErrorCode};
use crate::exchange::{ColumnMap, ColumnMapError, CsvError, CsvReader, Note};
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
    /// `text/csv`: header `t,u,f,ddy[,y]` in any order (or as a [`ColumnMap`] says), all
    /// or nothing.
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

/// Why a body could not be parsed: what is wrong ([`ParseErrorKind`]) and the record it
/// is in, when it is about one (0-based).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{kind}")]
pub struct ParseError {
    kind: ParseErrorKind,
    record: Option<usize>,
}

/// What is wrong with a body.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ParseErrorKind {
    /// The CSV reader's error (header, record, non-finite value).
    #[error("CSV body: {0}")]
    Csv(CsvError),
    /// A column mapping that does not parse (for an `X-Flexid-Columns` header).
    #[error("column mapping: {0}")]
    Columns(ColumnMapError),
    /// The binary field list (`X-Flexid-Fields`).
    #[error("X-Flexid-Fields: {0}")]
    Fields(String),
    /// The body as a whole (JSON structure, an element too long).
    #[error("{0}")]
    Body(String),
    /// One record (JSON, NDJSON, binary).
    #[error("{0}")]
    Record(String),
    /// A line that is not UTF-8 (NDJSON).
    #[error("body is not UTF-8")]
    NotUtf8,
}

impl ParseError {
    fn new(kind: ParseErrorKind, record: Option<usize>) -> Self {
        Self { kind, record }
    }

    /// What is wrong.
    pub fn kind(&self) -> &ParseErrorKind {
        &self.kind
    }

    /// The offending record (0-based), when the error is about one.
    pub fn record(&self) -> Option<usize> {
        self.record
    }
}

impl From<CsvError> for ParseError {
    fn from(e: CsvError) -> Self {
        let record = e.record();
        Self::new(ParseErrorKind::Csv(e), record)
    }
}

impl From<ColumnMapError> for ParseError {
    fn from(e: ColumnMapError) -> Self {
        Self::new(ParseErrorKind::Columns(e), None)
    }
}

/// The API's answer to a body that does not parse; the codes are a contract.
impl From<ParseError> for ApiError {
    fn from(e: ParseError) -> Self {
        let detail = e.to_string();
        let code = match &e.kind {
            ParseErrorKind::Csv(CsvError::NotFinite { .. }) => ErrorCode::NonFinite,
            ParseErrorKind::Csv(CsvError::TimeNotIncreasing { .. }) => ErrorCode::TimeNotIncreasing,
            ParseErrorKind::Csv(
                CsvError::FieldCount { .. } | CsvError::NotANumber { .. } | CsvError::Empty { .. },
            )
            | ParseErrorKind::Record(_) => ErrorCode::MalformedRecord,
            ParseErrorKind::Body(_) => ErrorCode::MalformedBody,
            _ => ErrorCode::BadRequest,
        };
        let api = ApiError::new(code, detail);
        match e.record {
            Some(i) => api.at(i),
            None => api,
        }
    }
}

fn record_error(index: usize, detail: String) -> ParseError {
    ParseError::new(ParseErrorKind::Record(detail), Some(index))
}

fn body_error(detail: impl Into<String>) -> ParseError {
    ParseError::new(ParseErrorKind::Body(detail.into()), None)
}

fn fields_error(detail: String) -> ParseError {
    ParseError::new(ParseErrorKind::Fields(detail), None)
}

const COLUMNS: [&str; 5] = ["t", "u", "f", "ddy", "y"];

/// Maps the binary field list to the five sample fields (every name must be known: a
/// binary record has no header to skip a column by).
fn binary_fields(names: &[&str]) -> Result<[Option<usize>; 5], ParseError> {
    let mut index = [None; 5];
    for (i, name) in names.iter().enumerate() {
        let name = name.trim();
        match COLUMNS.iter().position(|&c| c == name) {
            Some(c) if index[c].is_some() => {
                return Err(fields_error(format!("column '{name}' appears twice")));
            }
            Some(c) => index[c] = Some(i),
            None => {
                return Err(fields_error(format!(
                    "unknown column '{name}' (known: t,u,f,ddy,y)"
                )));
            }
        }
    }
    for c in 0..3 {
        if index[c].is_none() {
            return Err(fields_error(format!("missing column '{}'", COLUMNS[c])));
        }
    }
    Ok(index)
}

/// An incremental parser of one body.
pub struct BodyParser {
    format: Format,
    /// Bytes of an incomplete line or record.
    pending: Vec<u8>,
    /// Binary field map.
    index: [Option<usize>; 5],
    fields: usize,
    records: usize,
    /// Where an incremental scan of a JSON array stands.
    json: JsonScan,
    /// The CSV reader.
    csv: Option<CsvReader>,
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

impl BodyParser {
    /// A parser for `format`; `fields` is the binary field list (`X-Flexid-Fields`),
    /// `columns` where a CSV body's fields are (default: under their own names).
    pub fn new(
        format: Format,
        fields: Option<&str>,
        columns: Option<ColumnMap>,
    ) -> Result<Self, ParseError> {
        let mut p = Self {
            format,
            pending: Vec::new(),
            index: [None; 5],
            fields: 0,
            records: 0,
            json: JsonScan::default(),
            csv: None,
        };
        match format {
            Format::Binary => {
                let names: Vec<&str> = fields.unwrap_or("t,u,f,ddy").split(',').collect();
                p.index = binary_fields(&names)?;
                p.fields = names.len();
            }
            Format::Csv => p.csv = Some(CsvReader::new(columns)),
            Format::Json | Format::Ndjson => {}
        }
        Ok(p)
    }

    /// Records parsed so far.
    pub fn records(&self) -> usize {
        match &self.csv {
            Some(csv) => csv.records(),
            None => self.records,
        }
    }

    /// What the CSV reader noted so far (ignored columns, delimiter, units, decimal
    /// comma), for the log; empty for the other formats.
    pub fn notes(&self) -> &[Note] {
        self.csv.as_ref().map_or(&[], |c| c.notes())
    }

    /// Feeds a chunk; parsed samples are appended to `out`.
    pub fn feed(&mut self, chunk: &[u8], out: &mut Vec<Sample>) -> Result<(), ParseError> {
        match self.format {
            Format::Json => self.scan_json(chunk, out),
            Format::Csv => Ok(self.csv_reader().feed(chunk, out)?),
            Format::Binary => {
                self.pending.extend_from_slice(chunk);
                let size = 8 * self.fields;
                let whole = self.pending.len() / size * size;
                let mut values = vec![0.0; self.fields];
                for rec in self.pending[..whole].chunks_exact(size) {
                    for (v, b) in values.iter_mut().zip(rec.chunks_exact(8)) {
                        *v = f64::from_le_bytes(b.try_into().expect("8 bytes"));
                    }
                    out.push(sample_from(&values, &self.index));
                    self.records += 1;
                }
                self.pending.drain(..whole);
                Ok(())
            }
            Format::Ndjson => {
                self.pending.extend_from_slice(chunk);
                let Some(last_newline) = self.pending.iter().rposition(|&b| b == b'\n') else {
                    return Ok(());
                };
                let complete: Vec<u8> = self.pending.drain(..=last_newline).collect();
                for line in complete.split(|&b| b == b'\n') {
                    self.ndjson_line(line, out)?;
                }
                Ok(())
            }
        }
    }

    fn csv_reader(&mut self) -> &mut CsvReader {
        self.csv.as_mut().expect("a CSV body has a CSV reader")
    }

    fn scan_json(&mut self, chunk: &[u8], out: &mut Vec<Sample>) -> Result<(), ParseError> {
        for &b in chunk {
            let j = &mut self.json;
            if j.ended {
                if !b.is_ascii_whitespace() {
                    return Err(body_error("JSON body: text after the array"));
                }
                continue;
            }
            if !j.started {
                match b {
                    b'[' => j.started = true,
                    _ if b.is_ascii_whitespace() => {}
                    _ => {
                        return Err(body_error(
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
                        return Err(record_error(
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
                return Err(ParseError::new(
                    ParseErrorKind::Body(format!(
                        "record {}: longer than {MAX_ELEMENT} bytes",
                        self.records
                    )),
                    Some(self.records),
                ));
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
                            record_error(self.records, format!("record {}: {e}", self.records))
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

    fn ndjson_line(&mut self, line: &[u8], out: &mut Vec<Sample>) -> Result<(), ParseError> {
        let text = std::str::from_utf8(line)
            .map_err(|_| ParseError::new(ParseErrorKind::NotUtf8, Some(self.records)))?
            .trim();
        if text.is_empty() {
            return Ok(());
        }
        let w: WireSample = serde_json::from_str(text)
            .map_err(|e| record_error(self.records, format!("record {}: {e}", self.records)))?;
        out.push(w.into());
        self.records += 1;
        Ok(())
    }

    /// The end of the body: what is left must be complete.
    pub fn finish(&mut self, out: &mut Vec<Sample>) -> Result<(), ParseError> {
        match self.format {
            Format::Json => {
                let j = &self.json;
                if !j.started {
                    Err(body_error(
                        "JSON body: expected an array of {t,u,f,ddy?,y?}",
                    ))
                } else if !j.ended {
                    Err(body_error(format!(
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
                    Err(record_error(
                        self.records,
                        format!(
                            "binary body ends inside a record ({} stray bytes; a record is {} bytes)",
                            self.pending.len(),
                            8 * self.fields
                        ),
                    ))
                }
            }
            Format::Csv => Ok(self.csv_reader().finish(out)?),
            Format::Ndjson => {
                let rest = std::mem::take(&mut self.pending);
                self.ndjson_line(&rest, out)
            }
        }
    }
}

/// [`BodyParser`] answering [`ApiError`]s (what the routes use); logs the CSV reader's
/// notes as they come.
pub struct Parser {
    inner: BodyParser,
    logged: usize,
}

impl Parser {
    /// A parser for `format`; `fields` is the binary field list (`X-Flexid-Fields`).
    pub fn new(format: Format, fields: Option<&str>) -> Result<Self, ApiError> {
        Self::with_columns(format, fields, None)
    }

    /// A parser whose CSV fields are where `columns` says.
    pub fn with_columns(
        format: Format,
        fields: Option<&str>,
        columns: Option<ColumnMap>,
    ) -> Result<Self, ApiError> {
        Ok(Self {
            inner: BodyParser::new(format, fields, columns)?,
            logged: 0,
        })
    }

    /// Records parsed so far.
    pub fn records(&self) -> usize {
        self.inner.records()
    }

    /// Feeds a chunk; parsed samples are appended to `out`.
    pub fn feed(&mut self, chunk: &[u8], out: &mut Vec<Sample>) -> Result<(), ApiError> {
        let result = self.inner.feed(chunk, out);
        self.log_notes();
        Ok(result?)
    }

    /// The end of the body: what is left must be complete.
    pub fn finish(&mut self, out: &mut Vec<Sample>) -> Result<(), ApiError> {
        let result = self.inner.finish(out);
        self.log_notes();
        Ok(result?)
    }

    fn log_notes(&mut self) {
        for note in &self.inner.notes()[self.logged..] {
            tracing::info!(%note, "CSV body");
        }
        self.logged = self.inner.notes().len();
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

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
//!
//! `mod.rs` holds the formats, the wire record and [`Parser`]; `body.rs` the incremental
//! [`BodyParser`]; `error.rs` [`ParseError`] and its mapping onto the wire codes.

mod body;
mod error;

pub use body::BodyParser;
pub use error::{ParseError, ParseErrorKind};

use super::error::ApiError;
use crate::exchange::ColumnMap;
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
    /// The periodic process force's fundamental [Hz] (spindle speed times teeth), issue
    /// 13's optional field: accepted, not yet used by the identifiers.
    #[serde(default)]
    #[allow(dead_code)]
    tooth_hz: Option<f64>,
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

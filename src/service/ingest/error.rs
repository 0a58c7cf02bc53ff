//! Why a body could not be parsed, and the wire code each reason answers.

use crate::exchange::{ColumnMapError, CsvError};
use crate::service::error::{ApiError, ErrorCode};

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
    pub(super) fn new(kind: ParseErrorKind, record: Option<usize>) -> Self {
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

pub(super) fn record_error(index: usize, detail: String) -> ParseError {
    ParseError::new(ParseErrorKind::Record(detail), Some(index))
}

pub(super) fn body_error(detail: impl Into<String>) -> ParseError {
    ParseError::new(ParseErrorKind::Body(detail.into()), None)
}

pub(super) fn fields_error(detail: String) -> ParseError {
    ParseError::new(ParseErrorKind::Fields(detail), None)
}

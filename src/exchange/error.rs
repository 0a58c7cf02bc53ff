//! Why a text recording could not be read.

use super::columns::Field;

/// Why a recording could not be read. Record errors name the record (0-based, the header
/// not counted) and the line (1-based, in the text).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CsvError {
    /// The text has no header line.
    #[error("no header line (need t,u,f and optionally ddy,y)")]
    NoHeader,
    /// A required column (or one the mapping names) is not in the header.
    #[error(
        "missing column '{header}'{} (the header has: {found})",
        if header == field.name() { String::new() } else { format!(" for {field}") }
    )]
    MissingColumn {
        /// The field.
        field: Field,
        /// The header looked for.
        header: String,
        /// The header found, its names joined by `, `.
        found: String,
    },
    /// Two columns give the same field.
    #[error("columns '{first}' and '{second}' both give {field}")]
    DuplicateColumn {
        /// The field.
        field: Field,
        /// One column.
        first: String,
        /// The other.
        second: String,
    },
    /// A header's unit is not one of its field's, and no scale says how to convert it.
    #[error(
        "column '{header}': '{unit}' is not a unit of {field} (use {known}, or map it with a scale: {field}=...*factor)"
    )]
    UnknownUnit {
        /// The column.
        header: String,
        /// The field.
        field: Field,
        /// The unit written.
        unit: String,
        /// The units accepted.
        known: String,
    },
    /// The header's unit and the mapping's differ.
    #[error("column '{header}': the mapping says {mapped}, the header says {written}")]
    UnitConflict {
        /// The column.
        header: String,
        /// The mapping's unit.
        mapped: &'static str,
        /// The header's unit.
        written: &'static str,
    },
    /// A line is not UTF-8.
    #[error("record {record} (line {line}): not UTF-8")]
    NotUtf8 {
        /// 0-based record.
        record: usize,
        /// 1-based line.
        line: u64,
    },
    /// A record has more or fewer fields than the header.
    #[error("record {record} (line {line}): {found} fields, the header has {expected}")]
    FieldCount {
        /// 0-based record.
        record: usize,
        /// 1-based line.
        line: u64,
        /// Fields in the record.
        found: usize,
        /// Fields in the header.
        expected: usize,
    },
    /// A field is not a number.
    #[error("record {record} (line {line}), column '{column}': '{text}' is not a number")]
    NotANumber {
        /// 0-based record.
        record: usize,
        /// 1-based line.
        line: u64,
        /// The column's header.
        column: String,
        /// What was there (at most 32 characters).
        text: String,
    },
    /// A field is NaN or infinite (as written, or once scaled).
    #[error("record {record} (line {line}), column '{column}': '{text}' is not finite")]
    NotFinite {
        /// 0-based record.
        record: usize,
        /// 1-based line.
        line: u64,
        /// The column's header.
        column: String,
        /// What was there (at most 32 characters).
        text: String,
    },
    /// A required field is empty.
    #[error("record {record} (line {line}), column '{column}': empty (required)")]
    Empty {
        /// 0-based record.
        record: usize,
        /// 1-based line.
        line: u64,
        /// The column's header.
        column: String,
    },
    /// Time does not increase (checked by [`super::SampleReader`], not here: the service's
    /// pipeline checks it against the axis's last sample).
    #[error("record {record}: t = {t} s does not increase (previous {previous} s)")]
    TimeNotIncreasing {
        /// 0-based record.
        record: usize,
        /// This record's time.
        t: f64,
        /// The previous record's.
        previous: f64,
    },
    /// Reading the text failed.
    #[error("reading: {0}")]
    Read(String),
}

impl CsvError {
    /// The offending record (0-based), for errors about one.
    pub fn record(&self) -> Option<usize> {
        match self {
            CsvError::NotUtf8 { record, .. }
            | CsvError::FieldCount { record, .. }
            | CsvError::NotANumber { record, .. }
            | CsvError::NotFinite { record, .. }
            | CsvError::Empty { record, .. }
            | CsvError::TimeNotIncreasing { record, .. } => Some(*record),
            _ => None,
        }
    }
}

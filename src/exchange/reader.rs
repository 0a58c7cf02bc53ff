//! The one sample reader for every text recording: CSV files for the command line, CSV
//! bodies for the service. Incremental: fed chunks as they arrive, it never holds more
//! than the line it has not seen the end of.
//!
//! - The header names the columns (matched to a [`ColumnMap`], case-insensitively); a
//!   header `name [unit]` matches `name` and its unit is converted to SI; columns nobody
//!   asked for are ignored, with a [`Note`].
//! - Quoted fields (`"t"`, `"a ""b"""`) and a UTF-8 byte-order mark are accepted.
//! - The delimiter is the header's most frequent one of `,` `;` and tab; in a `;` or
//!   tab file a comma is the decimal separator (`1,5`).
//! - NaN and infinities are refused, naming the record (0-based, header not counted)
//!   and the line (1-based, the header's included).
//! - Lines end with `\n` (a `\r` before it is dropped); blank lines are skipped.

use super::columns::{ColumnMap, Field, split_unit};
use super::error::CsvError;
use crate::sample::Sample;
use std::borrow::Cow;
use std::fmt;

/// What the reader did that the caller should know of (print it, log it).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Note {
    /// Columns no field asked for.
    Ignored(Vec<String>),
    /// The delimiter, when it is not a comma.
    Delimiter(char),
    /// Numbers are written with a decimal comma (first seen on this line).
    DecimalComma {
        /// 1-based line.
        line: u64,
    },
    /// A column is converted to SI.
    Converted {
        /// The field.
        field: Field,
        /// The column.
        header: String,
        /// The unit converted from.
        unit: &'static str,
    },
    /// A header's unit is not one of its field's: the column is read as written, times
    /// the mapping's scale.
    ScaledAsWritten {
        /// The field.
        field: Field,
        /// The column.
        header: String,
        /// The scale.
        scale: f64,
    },
}

impl fmt::Display for Note {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Note::Ignored(names) => write!(f, "ignored columns: {}", names.join(", ")),
            Note::Delimiter(c) => write!(f, "delimiter {c:?}"),
            Note::DecimalComma { line } => write!(f, "decimal comma (from line {line})"),
            Note::Converted {
                field,
                header,
                unit,
            } => write!(f, "{field} from '{header}' in {unit}, converted to SI"),
            Note::ScaledAsWritten {
                field,
                header,
                scale,
            } => write!(f, "{field} from '{header}' times {scale}"),
        }
    }
}

/// The columns of a header: where each field is and its factor to SI.
#[derive(Debug, Clone)]
struct Layout {
    delimiter: char,
    fields: usize,
    columns: [Option<(usize, f64)>; 5],
    names: Vec<String>,
}

/// The incremental reader. Feed it chunks, then [`finish`](Self::finish) it.
#[derive(Debug, Clone)]
pub struct CsvReader {
    map: ColumnMap,
    pending: Vec<u8>,
    layout: Option<Layout>,
    records: usize,
    line: u64,
    decimal_comma: bool,
    notes: Vec<Note>,
}

impl CsvReader {
    /// A reader; without a mapping every field is read from its own name in SI units.
    pub fn new(map: Option<ColumnMap>) -> Self {
        Self {
            map: map.unwrap_or_default(),
            pending: Vec::new(),
            layout: None,
            records: 0,
            line: 0,
            decimal_comma: false,
            notes: Vec::new(),
        }
    }

    /// Records read so far.
    pub fn records(&self) -> usize {
        self.records
    }

    /// Lines consumed so far (blank ones and the header included).
    pub fn line(&self) -> u64 {
        self.line
    }

    /// Whether the header has been read.
    pub fn has_header(&self) -> bool {
        self.layout.is_some()
    }

    /// Whether the header has a column for `field` (false before the header).
    pub fn has(&self, field: Field) -> bool {
        self.layout
            .as_ref()
            .is_some_and(|l| l.columns[field.index()].is_some())
    }

    /// What the reader noted so far, in order.
    pub fn notes(&self) -> &[Note] {
        &self.notes
    }

    /// Feeds a chunk; the records of its complete lines are appended to `out`.
    pub fn feed(&mut self, chunk: &[u8], out: &mut Vec<Sample>) -> Result<(), CsvError> {
        let Some(last) = chunk.iter().rposition(|&b| b == b'\n') else {
            self.pending.extend_from_slice(chunk);
            return Ok(());
        };
        if self.pending.is_empty() {
            return self.lines(&chunk[..last], out).map(|()| {
                self.pending.extend_from_slice(&chunk[last + 1..]);
            });
        }
        self.pending.extend_from_slice(&chunk[..last]);
        let complete = std::mem::replace(&mut self.pending, chunk[last + 1..].to_vec());
        self.lines(&complete, out)
    }

    /// The end of the text: the last line may lack its newline; a text without a header
    /// is refused.
    pub fn finish(&mut self, out: &mut Vec<Sample>) -> Result<(), CsvError> {
        let rest = std::mem::take(&mut self.pending);
        if !rest.is_empty() {
            self.one_line(&rest, out)?;
        }
        if self.layout.is_none() {
            return Err(CsvError::NoHeader);
        }
        Ok(())
    }

    /// Whole lines, separated by `\n` (no final newline).
    fn lines(&mut self, text: &[u8], out: &mut Vec<Sample>) -> Result<(), CsvError> {
        for line in text.split(|&b| b == b'\n') {
            self.one_line(line, out)?;
        }
        Ok(())
    }

    fn one_line(&mut self, line: &[u8], out: &mut Vec<Sample>) -> Result<(), CsvError> {
        self.line += 1;
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        let text = std::str::from_utf8(line).map_err(|_| CsvError::NotUtf8 {
            record: self.records,
            line: self.line,
        })?;
        if text.trim().is_empty() {
            return Ok(());
        }
        match &self.layout {
            None => {
                let text = text.strip_prefix('\u{feff}').unwrap_or(text);
                let layout = self.header(text)?;
                self.layout = Some(layout);
            }
            Some(layout) => {
                let (sample, comma) = self.record(layout, text)?;
                if comma && !self.decimal_comma {
                    self.decimal_comma = true;
                    self.notes.push(Note::DecimalComma { line: self.line });
                }
                out.push(sample);
                self.records += 1;
            }
        }
        Ok(())
    }

    fn header(&mut self, text: &str) -> Result<Layout, CsvError> {
        let delimiter = detect_delimiter(text);
        let names: Vec<String> = split(text, delimiter)
            .into_iter()
            .map(|c| unquote(c).into_owned())
            .collect();
        let mut columns = [None; 5];
        let mut used = vec![false; names.len()];
        for field in Field::ALL {
            let col = self.map.column(field);
            let mut found: Option<(usize, Option<&str>)> = None;
            for (i, name) in names.iter().enumerate() {
                let unit = if name.eq_ignore_ascii_case(&col.header) {
                    None
                } else {
                    match split_unit(name) {
                        Some((base, unit)) if base.eq_ignore_ascii_case(&col.header) => Some(unit),
                        _ => continue,
                    }
                };
                if let Some((j, _)) = found {
                    return Err(CsvError::DuplicateColumn {
                        field,
                        first: names[j].clone(),
                        second: name.clone(),
                    });
                }
                found = Some((i, unit));
            }
            let Some((i, written)) = found else {
                if field.required() || self.map.is_mapped(field) {
                    return Err(CsvError::MissingColumn {
                        field,
                        header: col.header.clone(),
                        found: names.join(", "),
                    });
                }
                continue;
            };
            used[i] = true;
            let header = &names[i];
            let unit = match (col.unit, written.map(|w| (w, field.unit(w)))) {
                (Some(m), Some((_, Some(w)))) if m.factor != w.factor => {
                    return Err(CsvError::UnitConflict {
                        header: header.clone(),
                        mapped: m.symbol,
                        written: w.symbol,
                    });
                }
                (Some(m), _) => Some(m),
                (None, Some((_, Some(w)))) => Some(w),
                (None, Some((w, None))) => match col.scale {
                    Some(scale) => {
                        self.notes.push(Note::ScaledAsWritten {
                            field,
                            header: header.clone(),
                            scale,
                        });
                        None
                    }
                    None => {
                        return Err(CsvError::UnknownUnit {
                            header: header.clone(),
                            field,
                            unit: w.to_string(),
                            known: field.unit_list(),
                        });
                    }
                },
                (None, None) => None,
            };
            if let Some(u) = unit.filter(|u| u.factor != 1.0) {
                self.notes.push(Note::Converted {
                    field,
                    header: header.clone(),
                    unit: u.symbol,
                });
            }
            let factor = unit.map_or(1.0, |u| u.factor) * col.scale.unwrap_or(1.0);
            columns[field.index()] = Some((i, factor));
        }
        if delimiter != ',' {
            self.notes.push(Note::Delimiter(delimiter));
        }
        let ignored: Vec<String> = names
            .iter()
            .zip(&used)
            // `tooth_hz` (issue 13's optional column) is known and not yet used: no note.
            .filter(|(n, u)| !**u && !n.is_empty() && !n.eq_ignore_ascii_case("tooth_hz"))
            .map(|(n, _)| n.clone())
            .collect();
        if !ignored.is_empty() {
            self.notes.push(Note::Ignored(ignored));
        }
        Ok(Layout {
            delimiter,
            fields: names.len(),
            columns,
            names,
        })
    }

    /// One record; also whether a decimal comma was read.
    fn record(&self, layout: &Layout, text: &str) -> Result<(Sample, bool), CsvError> {
        let cells = split(text, layout.delimiter);
        if cells.len() != layout.fields {
            return Err(CsvError::FieldCount {
                record: self.records,
                line: self.line,
                found: cells.len(),
                expected: layout.fields,
            });
        }
        let mut comma = false;
        let mut value = |field: Field| -> Result<Option<f64>, CsvError> {
            let Some((i, factor)) = layout.columns[field.index()] else {
                return Ok(None);
            };
            let column = || layout.names[i].clone();
            let raw = unquote(cells[i]);
            if raw.is_empty() {
                return if field.required() {
                    Err(CsvError::Empty {
                        record: self.records,
                        line: self.line,
                        column: column(),
                    })
                } else {
                    Ok(None)
                };
            }
            let shown = || raw.chars().take(32).collect::<String>();
            let not_a_number = || CsvError::NotANumber {
                record: self.records,
                line: self.line,
                column: column(),
                text: shown(),
            };
            let v: f64 = if layout.delimiter != ',' && raw.contains(',') {
                comma = true;
                // `1.234,5`: thousands separators are not read.
                if raw.contains('.') {
                    return Err(not_a_number());
                }
                raw.replace(',', ".").parse()
            } else {
                raw.parse()
            }
            .map_err(|_| not_a_number())?;
            let v = v * factor;
            if !v.is_finite() {
                return Err(CsvError::NotFinite {
                    record: self.records,
                    line: self.line,
                    column: column(),
                    text: shown(),
                });
            }
            Ok(Some(v))
        };
        let required = |v: Option<f64>| v.expect("a required column has a value or an error");
        let sample = Sample {
            t: required(value(Field::T)?),
            u: required(value(Field::U)?),
            f: required(value(Field::F)?),
            ddy: value(Field::Ddy)?,
            y: value(Field::Y)?,
        };
        Ok((sample, comma))
    }
}

/// The header's most frequent delimiter outside quotes (`,` on a tie or none).
fn detect_delimiter(header: &str) -> char {
    let mut counts = [0usize; 3];
    let mut quoted = false;
    for c in header.chars() {
        match c {
            '"' => quoted = !quoted,
            ',' if !quoted => counts[0] += 1,
            ';' if !quoted => counts[1] += 1,
            '\t' if !quoted => counts[2] += 1,
            _ => {}
        }
    }
    let best = (0..3).max_by_key(|&i| (counts[i], 2 - i)).unwrap_or(0);
    [',', ';', '\t'][best]
}

/// The raw fields of a line (quotes kept), split at `delimiter` outside quotes.
fn split(line: &str, delimiter: char) -> Vec<&str> {
    let mut cells = Vec::new();
    let mut quoted = false;
    let mut start = 0;
    for (i, c) in line.char_indices() {
        if c == '"' {
            quoted = !quoted;
        } else if c == delimiter && !quoted {
            cells.push(&line[start..i]);
            start = i + c.len_utf8();
        }
    }
    cells.push(&line[start..]);
    cells
}

/// A field trimmed, its quotes removed (`"a ""b"""` is `a "b"`).
fn unquote(cell: &str) -> Cow<'_, str> {
    let cell = cell.trim();
    match cell
        .strip_prefix('"')
        .and_then(|c| c.strip_suffix('"'))
        .map(str::trim)
    {
        Some(inner) if inner.contains("\"\"") => Cow::Owned(inner.replace("\"\"", "\"")),
        Some(inner) => Cow::Borrowed(inner),
        None => Cow::Borrowed(cell),
    }
}

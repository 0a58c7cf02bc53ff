//! The incremental parser of one body (JSON array, NDJSON, CSV, packed f64), fed chunks as
//! they arrive; it knows nothing of HTTP.

use super::Format;
use super::WireSample;
use super::error::{ParseError, ParseErrorKind, body_error, fields_error, record_error};
use crate::exchange::{ColumnMap, CsvReader, Note};
use crate::sample::Sample;

/// The binary record's fields; `tooth_hz` (the periodic process force's fundamental, issue
/// 13's optional field) is accepted and not yet used by the identifiers.
const COLUMNS: [&str; 6] = ["t", "u", "f", "ddy", "y", "tooth_hz"];

/// Maps the binary field list to the five sample fields (every name must be known: a
/// binary record has no header to skip a column by).
fn binary_fields(names: &[&str]) -> Result<[Option<usize>; 6], ParseError> {
    let mut index = [None; 6];
    for (i, name) in names.iter().enumerate() {
        let name = name.trim();
        match COLUMNS.iter().position(|&c| c == name) {
            Some(c) if index[c].is_some() => {
                return Err(fields_error(format!("column '{name}' appears twice")));
            }
            Some(c) => index[c] = Some(i),
            None => {
                return Err(fields_error(format!(
                    "unknown column '{name}' (known: t,u,f,ddy,y,tooth_hz)"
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
    index: [Option<usize>; 6],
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

fn sample_from(values: &[f64], index: &[Option<usize>; 6]) -> Sample {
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
            index: [None; 6],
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

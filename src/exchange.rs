//! The project's exchange format: CSV with the header `t,u,f,ddy,y` in SI units
//! (s, m, N, m/s², m), and the simulator's truth `t,wn_rad_s,xi,m1_kg,mu,y,dy,ddy`.
//!
//! Readers take the columns in any order, by header name; `t`, `u` and `f` are required,
//! `ddy` (accelerometer) and `y` (TCP reference encoder) are optional, an empty field is
//! a missing value, other columns are ignored. Numbers are written in Rust's shortest
//! round-trip form, so a file read back gives the same bits.

use crate::sample::Sample;
use crate::sim::Truth;
use std::io::{self, Read, Write};

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExchangeError {
    /// A required column is missing from the header.
    #[error("missing column '{0}' in the header (need t,u,f and optionally ddy,y)")]
    MissingColumn(&'static str),
    /// A column name appears twice.
    #[error("column '{0}' appears twice in the header")]
    DuplicateColumn(String),
    /// A field is not a finite number.
    #[error("line {line}, column '{column}': '{text}' is not a finite number")]
    BadNumber {
        /// 1-based line in the file (the header is line 1).
        line: u64,
        /// The column's name.
        column: &'static str,
        /// What was there.
        text: String,
    },
    /// A required field is empty.
    #[error("line {line}, column '{column}': empty (required)")]
    Empty {
        /// 1-based line in the file.
        line: u64,
        /// The column's name.
        column: &'static str,
    },
    /// Time does not increase.
    #[error("line {line}: t = {t} does not increase (previous {previous})")]
    TimeNotIncreasing {
        /// 1-based line in the file.
        line: u64,
        /// This row's time.
        t: f64,
        /// The previous row's time.
        previous: f64,
    },
    /// The CSV itself is malformed (or the read failed).
    #[error("CSV: {0}")]
    Csv(#[from] csv::Error),
}

const COLUMNS: [&str; 5] = ["t", "u", "f", "ddy", "y"];

/// Reads samples from CSV, one row at a time.
pub struct SampleReader<R: Read> {
    rows: csv::StringRecordsIntoIter<R>,
    /// Index of each of `t,u,f,ddy,y` in a row.
    index: [Option<usize>; 5],
    previous_t: Option<f64>,
    line: u64,
}

impl<R: Read> SampleReader<R> {
    /// Reads the header and prepares to read rows.
    pub fn new(reader: R) -> Result<Self, ExchangeError> {
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(false)
            .from_reader(reader);
        let header = csv.headers()?.clone();
        let mut index = [None; 5];
        for (i, name) in header.iter().enumerate() {
            if let Some(c) = COLUMNS.iter().position(|&c| c == name) {
                if index[c].is_some() {
                    return Err(ExchangeError::DuplicateColumn(name.to_string()));
                }
                index[c] = Some(i);
            }
        }
        for c in 0..3 {
            if index[c].is_none() {
                return Err(ExchangeError::MissingColumn(COLUMNS[c]));
            }
        }
        Ok(Self {
            rows: csv.into_records(),
            index,
            previous_t: None,
            line: 1,
        })
    }

    /// Whether the recording has an accelerometer column.
    pub fn has_ddy(&self) -> bool {
        self.index[3].is_some()
    }

    /// Whether the recording has a TCP reference encoder column.
    pub fn has_y(&self) -> bool {
        self.index[4].is_some()
    }

    fn field(&self, row: &csv::StringRecord, c: usize) -> Result<Option<f64>, ExchangeError> {
        let Some(i) = self.index[c] else {
            return Ok(None);
        };
        let text = row.get(i).unwrap_or("");
        if text.is_empty() {
            return Ok(None);
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(ExchangeError::BadNumber {
                line: self.line,
                column: COLUMNS[c],
                text: text.chars().take(40).collect(),
            }),
        }
    }

    fn required(&self, row: &csv::StringRecord, c: usize) -> Result<f64, ExchangeError> {
        self.field(row, c)?.ok_or(ExchangeError::Empty {
            line: self.line,
            column: COLUMNS[c],
        })
    }

    /// Reads every remaining row.
    pub fn read_all(self) -> Result<Vec<Sample>, ExchangeError> {
        self.collect()
    }
}

impl<R: Read> Iterator for SampleReader<R> {
    type Item = Result<Sample, ExchangeError>;

    fn next(&mut self) -> Option<Self::Item> {
        let row = match self.rows.next()? {
            Ok(row) => row,
            Err(e) => return Some(Err(e.into())),
        };
        self.line = row.position().map_or(self.line + 1, |p| p.line());
        let parse = || -> Result<Sample, ExchangeError> {
            let t = self.required(&row, 0)?;
            if let Some(previous) = self.previous_t
                && t <= previous
            {
                return Err(ExchangeError::TimeNotIncreasing {
                    line: self.line,
                    t,
                    previous,
                });
            }
            Ok(Sample {
                t,
                u: self.required(&row, 1)?,
                f: self.required(&row, 2)?,
                ddy: self.field(&row, 3)?,
                y: self.field(&row, 4)?,
            })
        };
        let sample = parse();
        if let Ok(s) = &sample {
            self.previous_t = Some(s.t);
        }
        Some(sample)
    }
}

fn write_opt(w: &mut impl Write, v: Option<f64>) -> io::Result<()> {
    match v {
        Some(v) => write!(w, ",{v}"),
        None => w.write_all(b","),
    }
}

/// Writes samples as `t,u,f,ddy,y` CSV.
pub struct SampleWriter<W: Write> {
    out: W,
}

impl<W: Write> SampleWriter<W> {
    /// Writes the header.
    pub fn new(mut out: W) -> io::Result<Self> {
        writeln!(out, "t,u,f,ddy,y")?;
        Ok(Self { out })
    }

    /// Writes one row (a missing value as an empty field).
    pub fn write(&mut self, s: &Sample) -> io::Result<()> {
        write!(self.out, "{},{},{}", s.t, s.u, s.f)?;
        write_opt(&mut self.out, s.ddy)?;
        write_opt(&mut self.out, s.y)?;
        self.out.write_all(b"\n")
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Writes the simulator's truth as `t,wn_rad_s,xi,m1_kg,mu,y,dy,ddy` CSV.
pub struct TruthWriter<W: Write> {
    out: W,
}

impl<W: Write> TruthWriter<W> {
    /// Writes the header.
    pub fn new(mut out: W) -> io::Result<Self> {
        writeln!(out, "t,wn_rad_s,xi,m1_kg,mu,y,dy,ddy")?;
        Ok(Self { out })
    }

    /// Writes one row.
    pub fn write(&mut self, r: &Truth) -> io::Result<()> {
        writeln!(
            self.out,
            "{},{},{},{},{},{},{},{}",
            r.t, r.wn_rad_s, r.xi, r.m1_kg, r.mu, r.y, r.dy, r.ddy
        )
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_in_any_order_and_optional_ones() {
        let text = "f, t ,u,extra\n1.5,0.0,1e-3,x\n2.5,0.0001,2e-3,y\n";
        let r = SampleReader::new(text.as_bytes()).unwrap();
        assert!(!r.has_ddy() && !r.has_y());
        let v = r.read_all().unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(
            v[1],
            Sample {
                t: 1e-4,
                u: 2e-3,
                f: 2.5,
                ddy: None,
                y: None
            }
        );
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let s = [
            Sample {
                t: 0.0,
                u: 0.1 + 0.2,
                f: -1.0 / 3.0,
                ddy: Some(1e-300),
                y: None,
            },
            Sample {
                t: 1e-4,
                u: 5e-9,
                f: 12345.678,
                ddy: None,
                y: Some(-0.7),
            },
        ];
        let mut w = SampleWriter::new(Vec::new()).unwrap();
        for x in &s {
            w.write(x).unwrap();
        }
        let bytes = w.finish().unwrap();
        let back = SampleReader::new(bytes.as_slice())
            .unwrap()
            .read_all()
            .unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = SampleReader::new("t,u\n0,1\n".as_bytes()).err().unwrap();
        assert!(matches!(e, ExchangeError::MissingColumn("f")), "{e}");
        let e = SampleReader::new("t,u,f,ddy\n0,1,2,3\n1e-4,1,nan,3\n".as_bytes())
            .unwrap()
            .read_all()
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 3, column 'f': 'nan' is not a finite number"
        );
        let e = SampleReader::new("t,u,f\n0,1,2\n0,1,2\n".as_bytes())
            .unwrap()
            .read_all()
            .unwrap_err();
        assert!(
            matches!(e, ExchangeError::TimeNotIncreasing { line: 3, .. }),
            "{e}"
        );
        let e = SampleReader::new("t,u,f\n0,1\n".as_bytes())
            .unwrap()
            .read_all()
            .unwrap_err();
        assert!(matches!(e, ExchangeError::Csv(_)), "{e}");
    }
}

//! The project's exchange format: CSV with the header `t,u,f,ddy,y` in SI units
//! (s, m, N, m/s², m), and the simulator's truth `t,wn_rad_s,xi,m1_kg,mu,y,dy,ddy`.
//!
//! Reading is [`CsvReader`], the one reader of text recordings (files here, request
//! bodies in the service): columns by header name in any order and any case, picked and
//! scaled by a [`ColumnMap`] (`t=t_s,u=qm_m,f=vir_V*35.15`); `t`, `u` and `f` are
//! required, `ddy` (accelerometer) and `y` (TCP reference encoder) optional, an empty
//! field is a missing value, other columns are ignored with a [`Note`]; `,` `;` or tab
//! delimited, decimal commas in `;` files, quoted headers and a byte-order mark accepted;
//! NaN and infinities refused. [`SampleReader`] pulls it over a [`Read`] and checks that
//! time increases. Numbers are written in Rust's shortest round-trip form, so a file read
//! back gives the same bits.

pub mod columns;
pub mod error;
pub mod reader;

pub use columns::{Column, ColumnMap, ColumnMapError, Field, Unit};
pub use error::CsvError;
pub use reader::{CsvReader, Note};

use crate::sample::Sample;
use crate::sim::Truth;
use std::io::{self, Read, Write};

/// Bytes read from a file at a time.
const CHUNK: usize = 64 << 10;

/// Reads samples from a CSV file or stream, one record at a time, checking that time
/// increases.
pub struct SampleReader<R: Read> {
    input: R,
    reader: CsvReader,
    chunk: Vec<u8>,
    buffer: Vec<Sample>,
    at: usize,
    /// A record error met while reading ahead, given after the records before it.
    error: Option<CsvError>,
    ended: bool,
    previous_t: Option<f64>,
    next_record: usize,
}

impl<R: Read> SampleReader<R> {
    /// Reads the header (every field under its own name) and prepares to read records.
    pub fn new(input: R) -> Result<Self, CsvError> {
        Self::with_columns(input, None)
    }

    /// Reads the header, the fields where `map` says, and prepares to read records.
    pub fn with_columns(input: R, map: Option<ColumnMap>) -> Result<Self, CsvError> {
        let mut r = Self {
            input,
            reader: CsvReader::new(map),
            chunk: vec![0; CHUNK],
            buffer: Vec::new(),
            at: 0,
            error: None,
            ended: false,
            previous_t: None,
            next_record: 0,
        };
        while !r.reader.has_header() && !r.ended {
            r.fill();
            if !r.reader.has_header()
                && let Some(e) = r.error.take()
            {
                return Err(e);
            }
        }
        Ok(r)
    }

    /// Whether the recording has an accelerometer column.
    pub fn has_ddy(&self) -> bool {
        self.reader.has(Field::Ddy)
    }

    /// Whether the recording has a TCP reference encoder column.
    pub fn has_y(&self) -> bool {
        self.reader.has(Field::Y)
    }

    /// What the reader noted so far (ignored columns, delimiter, units, decimal comma).
    pub fn notes(&self) -> &[Note] {
        self.reader.notes()
    }

    /// Reads every remaining record.
    pub fn read_all(self) -> Result<Vec<Sample>, CsvError> {
        self.collect()
    }

    /// Reads the next chunk into the buffer (or ends the text).
    fn fill(&mut self) {
        self.buffer.clear();
        self.at = 0;
        let result = match self.input.read(&mut self.chunk) {
            Ok(0) => {
                self.ended = true;
                self.reader.finish(&mut self.buffer)
            }
            Ok(n) => self.reader.feed(&self.chunk[..n], &mut self.buffer),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(()),
            Err(e) => {
                self.ended = true;
                Err(CsvError::Read(e.to_string()))
            }
        };
        if let Err(e) = result {
            self.ended = true;
            self.error = Some(e);
        }
    }
}

impl<R: Read> Iterator for SampleReader<R> {
    type Item = Result<Sample, CsvError>;

    fn next(&mut self) -> Option<Self::Item> {
        while self.at == self.buffer.len() {
            if let Some(e) = self.error.take() {
                return Some(Err(e));
            }
            if self.ended {
                return None;
            }
            self.fill();
        }
        let s = self.buffer[self.at];
        self.at += 1;
        let record = self.next_record;
        self.next_record += 1;
        if let Some(previous) = self.previous_t
            && s.t <= previous
        {
            self.buffer.clear();
            self.at = 0;
            self.ended = true;
            self.error = None;
            return Some(Err(CsvError::TimeNotIncreasing {
                record,
                t: s.t,
                previous,
            }));
        }
        self.previous_t = Some(s.t);
        Some(Ok(s))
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
    fn errors_name_record_line_and_column() {
        let e = SampleReader::new("t,u\n0,1\n".as_bytes()).err().unwrap();
        assert!(
            matches!(
                e,
                CsvError::MissingColumn {
                    field: Field::F,
                    ..
                }
            ),
            "{e}"
        );
        let e = SampleReader::new("t,u,f,ddy\n0,1,2,3\n1e-4,1,nan,3\n".as_bytes())
            .unwrap()
            .read_all()
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "record 1 (line 3), column 'f': 'nan' is not finite"
        );
        let e = SampleReader::new("t,u,f\n0,1,2\n0,1,2\n".as_bytes())
            .unwrap()
            .read_all()
            .unwrap_err();
        assert!(
            matches!(e, CsvError::TimeNotIncreasing { record: 1, .. }),
            "{e}"
        );
        let e = SampleReader::new("t,u,f\n0,1\n".as_bytes())
            .unwrap()
            .read_all()
            .unwrap_err();
        assert!(matches!(e, CsvError::FieldCount { record: 0, .. }), "{e}");
        let e = SampleReader::new("\n\n".as_bytes()).err().unwrap();
        assert_eq!(e, CsvError::NoHeader);
    }

    /// A reader that hands out a few bytes at a time, as a pipe may.
    struct Trickle<'a>(&'a [u8]);

    impl Read for Trickle<'_> {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            let n = buf.len().min(self.0.len()).min(3);
            buf[..n].copy_from_slice(&self.0[..n]);
            self.0 = &self.0[n..];
            Ok(n)
        }
    }

    #[test]
    fn records_before_a_bad_one_come_first_whatever_the_reads() {
        let text = b"t,u,f\n0,1,2\n1,1,2\n2,1,inf\n3,1,2\n";
        let mut r = SampleReader::new(Trickle(text)).unwrap();
        assert_eq!(r.next().unwrap().unwrap().t, 0.0);
        assert_eq!(r.next().unwrap().unwrap().t, 1.0);
        let e = r.next().unwrap().unwrap_err();
        assert_eq!(e.record(), Some(2), "{e}");
        assert!(r.next().is_none());
        let all = SampleReader::new(text.as_slice()).unwrap();
        let mut n = 0;
        for s in all {
            if s.is_err() {
                break;
            }
            n += 1;
        }
        assert_eq!(n, 2);
    }
}

//! Fuzzing the ingestion: the incremental body parsers (`service::ingest`), the WebSocket
//! frame parser (`service::ws::parse_frame`) and `POST /v1/axes/{id}/samples` through the
//! real router, in process.
//!
//! Inputs: random bytes; valid bodies of random records (finite values from 5e-324 to
//! f64::MAX); the same bodies mutated (bit flips, truncation, duplicated and inserted
//! spans, NaN/inf/huge-number text, unicode, JSON and CSV punctuation); each split into
//! random chunks. Properties: nothing panics; a body parses the same whatever its
//! chunking (the same records, the same error); a valid body parses back to its records;
//! a rejection is a 4xx whose JSON has a non-empty `error` and `detail`, and its `index`
//! is the record after the last one parsed; JSON, NDJSON and CSV never yield a non-finite
//! value (CSV refuses it with 422 `non_finite`; binary may: its bits may be a NaN, and
//! the pipeline refuses it with 422);
//! over HTTP every answer is 2xx or 4xx with a JSON body, a refused batch changes
//! nothing, a refused stream applied exactly what it says, and `/healthz` keeps answering.
//!
//! A stateful sequence on one axis through the router and a store on disk: batches after
//! earlier batches in every format, on the grid, across short and long gaps, repeated and
//! going back in time; deletes and re-creates; restarts, after a shutdown's snapshots and
//! as after a crash; checked against a model of what the axis must hold (samples, last
//! time, what survives a restart).
//!
//! Seeded anew each run (the run's seed is printed; `FLEXID_FUZZ_SEED=N` replays a run);
//! a failing case is kept in `tests/fuzz-regressions/` and replayed first by every later
//! run. `FLEXID_FUZZ_CASES=N` runs N cases per property instead of the defaults; each
//! property prints how many inputs it tried (shrinking included).

use axum::body::Body;
use axum::http::{Request, StatusCode};
use flexid::Sample;
use flexid::service::AppState;
use flexid::service::error::ApiError;
use flexid::service::ingest::{Format, Parser};
use flexid::service::ws::parse_frame;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, FileFailurePersistence, RngSeed, TestCaseError, TestRunner};
use serde_json::Value;
use std::cell::Cell;
use std::fmt::Debug;
use tower::ServiceExt;

const FORMATS: [Format; 4] = [Format::Json, Format::Ndjson, Format::Csv, Format::Binary];

fn cases(default: u32) -> u32 {
    std::env::var("FLEXID_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// This run's seed: `FLEXID_FUZZ_SEED`, or new each run (from the clock), printed so that
/// a failure can be replayed.
fn run_seed() -> u64 {
    static SEED: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *SEED.get_or_init(|| {
        std::env::var("FLEXID_FUZZ_SEED")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| {
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_nanos() as u64)
                    .unwrap_or(0)
            })
    })
}

/// Runs `test` on `cases` inputs from `strategy`, seeded by `name` and this run's seed;
/// prints the count and how to replay. A failing case is persisted in
/// `tests/fuzz-regressions/<name>.txt` (commit it) and replayed first by every later run.
fn fuzz<S: Strategy>(
    name: &str,
    default_cases: u32,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) where
    S::Value: Debug,
{
    let cases = cases(default_cases);
    // FNV-1a of the name, mixed with the run's seed: another sequence per property and run.
    let seed = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    }) ^ run_seed();
    let regressions: &'static str = Box::leak(
        format!(
            "{}/tests/fuzz-regressions/{name}.txt",
            env!("CARGO_MANIFEST_DIR")
        )
        .into_boxed_str(),
    );
    let mut runner = TestRunner::new(Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(regressions))),
        ..Config::default()
    });
    let tried = Cell::new(0u64);
    let result = runner.run(&strategy, |v| {
        tried.set(tried.get() + 1);
        test(v)
    });
    println!(
        "fuzz {name}: {} inputs tried ({cases} cases, seed {seed:#x}; FLEXID_FUZZ_SEED={} replays this run)",
        tried.get(),
        run_seed()
    );
    if let Err(e) = result {
        panic!(
            "{name}: {e} (FLEXID_FUZZ_SEED={} replays it; the case is kept in {regressions})",
            run_seed()
        );
    }
}

// ---------------------------------------------------------------------------------------
// Parsing and the properties of one outcome.

/// What a parse gave: the records parsed (also before an error) and the result.
#[derive(Debug)]
struct Outcome {
    samples: Vec<Sample>,
    result: Result<(), ApiError>,
}

fn parse_chunks(format: Format, fields: Option<&str>, chunks: &[&[u8]]) -> Outcome {
    fn run(
        format: Format,
        fields: Option<&str>,
        chunks: &[&[u8]],
        out: &mut Vec<Sample>,
    ) -> Result<(), ApiError> {
        let mut p = Parser::new(format, fields)?;
        for c in chunks {
            p.feed(c, out)?;
        }
        p.finish(out)
    }
    let mut samples = Vec::new();
    let result = run(format, fields, chunks, &mut samples);
    Outcome { samples, result }
}

/// Splits `body` at the given points (any order, repeats allowed: empty chunks too).
fn split<'a>(body: &'a [u8], cuts: &[Index]) -> Vec<&'a [u8]> {
    let mut at: Vec<usize> = cuts.iter().map(|i| i.index(body.len() + 1)).collect();
    at.sort_unstable();
    let mut chunks = Vec::new();
    let mut from = 0;
    for a in at {
        chunks.push(&body[from..a]);
        from = a;
    }
    chunks.push(&body[from..]);
    chunks
}

/// A sample by its bits (NaN compares equal to itself).
fn key(s: &Sample) -> [Option<u64>; 5] {
    [
        Some(s.t.to_bits()),
        Some(s.u.to_bits()),
        Some(s.f.to_bits()),
        s.ddy.map(f64::to_bits),
        s.y.map(f64::to_bits),
    ]
}

fn keys(s: &[Sample]) -> Vec<[Option<u64>; 5]> {
    s.iter().map(key).collect()
}

/// A rejection: 4xx, and a JSON body with a non-empty `error` and `detail`.
fn check_error(e: &ApiError) -> Result<(), TestCaseError> {
    prop_assert!(
        e.status.is_client_error(),
        "status {} for {e:?} (want 4xx)",
        e.status
    );
    let v = serde_json::to_value(e).map_err(|x| TestCaseError::fail(x.to_string()))?;
    for field in ["error", "detail"] {
        let text = v[field].as_str().unwrap_or("");
        prop_assert!(!text.trim().is_empty(), "empty '{field}' in {v}");
    }
    Ok(())
}

/// The properties of one outcome of a body in `format`.
fn check_outcome(format: Format, o: &Outcome) -> Result<(), TestCaseError> {
    if let Err(e) = &o.result {
        check_error(e)?;
        if let Some(i) = e.index {
            prop_assert_eq!(i, o.samples.len(), "the error names record {}", i);
        }
    }
    if matches!(format, Format::Json | Format::Ndjson | Format::Csv) {
        for s in &o.samples {
            let finite = [s.t, s.u, s.f].iter().all(|v| v.is_finite())
                && s.ddy.is_none_or(f64::is_finite)
                && s.y.is_none_or(f64::is_finite);
            prop_assert!(finite, "{format:?} yielded a non-finite value: {s:?}");
        }
    }
    Ok(())
}

/// Parses `body` whole and in `cuts` chunks; checks both outcomes and that they agree.
fn check_body(
    format: Format,
    fields: Option<&str>,
    body: &[u8],
    cuts: &[Index],
) -> Result<Outcome, TestCaseError> {
    let whole = parse_chunks(format, fields, &[body]);
    check_outcome(format, &whole)?;
    let chunks = split(body, cuts);
    let chunked = parse_chunks(format, fields, &chunks);
    prop_assert_eq!(
        keys(&chunked.samples),
        keys(&whole.samples),
        "{:?}: records differ in {} chunks",
        format,
        chunks.len()
    );
    prop_assert_eq!(
        &chunked.result,
        &whole.result,
        "{:?}: result differs in {} chunks",
        format,
        chunks.len()
    );
    Ok(whole)
}

// ---------------------------------------------------------------------------------------
// Valid bodies.

/// One record; `None` is a missing optional value.
type Rec = (f64, f64, f64, Option<f64>, Option<f64>);

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1e3..1e3f64,
        4 => any::<f64>().prop_filter("finite", |v| v.is_finite()),
        1 => prop::sample::select(vec![
            0.0, -0.0, 1.0, -1.0, 0.1, 1e300, -1e300, 1e-300, 5e-324, -5e-324,
            f64::MAX, f64::MIN, f64::MIN_POSITIVE, f64::EPSILON, 1e22, 9007199254740993.0,
        ]),
    ]
}

fn record() -> impl Strategy<Value = Rec> {
    (
        number(),
        number(),
        number(),
        prop::option::of(number()),
        prop::option::of(number()),
    )
}

fn records() -> impl Strategy<Value = Vec<Rec>> {
    prop::collection::vec(record(), 0..12)
}

/// How a valid body is written: field order, separators, white space.
#[derive(Debug, Clone)]
struct Style {
    order: Vec<usize>,
    crlf: bool,
    spaces: bool,
    trailing_newline: bool,
    /// Binary and CSV: which optional columns to write, `[ddy, y]`.
    optional: [bool; 2],
}

fn style() -> impl Strategy<Value = Style> {
    (
        Just(vec![0usize, 1, 2, 3, 4]).prop_shuffle(),
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
        any::<[bool; 2]>(),
    )
        .prop_map(|(order, crlf, spaces, trailing_newline, optional)| Style {
            order,
            crlf,
            spaces,
            trailing_newline,
            optional,
        })
}

const NAMES: [&str; 5] = ["t", "u", "f", "ddy", "y"];

fn value(r: &Rec, c: usize) -> Option<f64> {
    match c {
        0 => Some(r.0),
        1 => Some(r.1),
        2 => Some(r.2),
        3 => r.3,
        _ => r.4,
    }
}

/// The columns written (CSV and binary), in order.
fn columns(st: &Style) -> Vec<usize> {
    st.order
        .iter()
        .copied()
        .filter(|&c| c < 3 || st.optional[c - 3])
        .collect()
}

/// `body` in `format`, the `X-Flexid-Fields` header it needs, and the records it holds.
fn render(format: Format, recs: &[Rec], st: &Style) -> (Vec<u8>, Option<String>, Vec<Sample>) {
    let nl = if st.crlf { "\r\n" } else { "\n" };
    let sp = if st.spaces { " " } else { "" };
    let object = |r: &Rec| {
        let fields: Vec<String> = st
            .order
            .iter()
            .filter_map(|&c| value(r, c).map(|v| format!("\"{}\":{sp}{v:?}", NAMES[c])))
            .collect();
        format!("{{{sp}{}{sp}}}", fields.join(&format!(",{sp}")))
    };
    let as_sample = |r: &Rec| Sample {
        t: r.0,
        u: r.1,
        f: r.2,
        ddy: r.3,
        y: r.4,
    };
    match format {
        Format::Json => {
            let items: Vec<String> = recs.iter().map(object).collect();
            let body = format!("{sp}[{sp}{}{sp}]{sp}", items.join(&format!(",{nl}{sp}")));
            (
                body.into_bytes(),
                None,
                recs.iter().map(as_sample).collect(),
            )
        }
        Format::Ndjson => {
            let mut body = recs.iter().map(object).collect::<Vec<_>>().join(nl);
            if st.trailing_newline {
                body.push_str(nl);
            }
            (
                body.into_bytes(),
                None,
                recs.iter().map(as_sample).collect(),
            )
        }
        Format::Csv => {
            let cols = columns(st);
            let header: Vec<&str> = cols.iter().map(|&c| NAMES[c]).collect();
            let mut lines = vec![header.join(&format!(",{sp}"))];
            for r in recs {
                let cells: Vec<String> = cols
                    .iter()
                    .map(|&c| value(r, c).map_or(String::new(), |v| format!("{v:?}")))
                    .collect();
                lines.push(cells.join(&format!("{sp},")));
            }
            let mut body = lines.join(nl);
            if st.trailing_newline {
                body.push_str(nl);
            }
            let want = recs
                .iter()
                .map(|r| Sample {
                    ddy: if st.optional[0] { r.3 } else { None },
                    y: if st.optional[1] { r.4 } else { None },
                    ..as_sample(r)
                })
                .collect();
            (body.into_bytes(), None, want)
        }
        Format::Binary => {
            let cols = columns(st);
            let fields = cols.iter().map(|&c| NAMES[c]).collect::<Vec<_>>().join(",");
            // A missing value is written as NaN (binary records have every field).
            let body = recs
                .iter()
                .flat_map(|r| cols.iter().map(|&c| value(r, c).unwrap_or(f64::NAN)))
                .flat_map(f64::to_le_bytes)
                .collect();
            let want = recs
                .iter()
                .map(|r| Sample {
                    ddy: st.optional[0].then(|| r.3.unwrap_or(f64::NAN)),
                    y: st.optional[1].then(|| r.4.unwrap_or(f64::NAN)),
                    ..as_sample(r)
                })
                .collect();
            (body, Some(fields), want)
        }
    }
}

/// `a` and `b` within 2 units in the last place, subnormals included (serde_json's
/// default float parser is not always correctly rounded; Rust's `str::parse`, which CSV
/// uses, is exact).
fn close(a: f64, b: f64) -> bool {
    a == b || (a.signum() == b.signum() && a.to_bits().abs_diff(b.to_bits()) <= 2)
}

fn same_records(format: Format, got: &[Sample], want: &[Sample]) -> Result<(), TestCaseError> {
    prop_assert_eq!(got.len(), want.len());
    if matches!(format, Format::Json | Format::Ndjson) {
        for (g, w) in got.iter().zip(want) {
            let ok = close(g.t, w.t)
                && close(g.u, w.u)
                && close(g.f, w.f)
                && g.ddy.is_some() == w.ddy.is_some()
                && g.y.is_some() == w.y.is_some()
                && g.ddy.zip(w.ddy).is_none_or(|(a, b)| close(a, b))
                && g.y.zip(w.y).is_none_or(|(a, b)| close(a, b));
            prop_assert!(ok, "{format:?}: got {g:?}, want {w:?}");
        }
    } else {
        prop_assert_eq!(keys(got), keys(want), "{:?}", format);
    }
    Ok(())
}

#[test]
fn valid_bodies_parse_back_to_their_records_in_any_chunking() {
    let strategy = (
        prop::sample::select(FORMATS.to_vec()),
        records(),
        style(),
        prop::collection::vec(any::<Index>(), 0..12),
    );
    fuzz(
        "valid_bodies",
        20_000,
        strategy,
        |(format, recs, st, cuts)| {
            let (body, fields, want) = render(format, &recs, &st);
            let whole = check_body(format, fields.as_deref(), &body, &cuts)?;
            prop_assert!(
                whole.result.is_ok(),
                "{format:?} refused a valid body: {:?}\n{}",
                whole.result,
                String::from_utf8_lossy(&body)
            );
            same_records(format, &whole.samples, &want)
        },
    );
}

// ---------------------------------------------------------------------------------------
// Random bytes and mutations.

/// Text that parsers trip over: non-finite and out-of-range numbers, odd number
/// syntaxes, unicode look-alikes, punctuation of both formats.
const TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "-NaN",
    "inf",
    "-inf",
    "+Infinity",
    "infinity",
    "1e400",
    "-1e400",
    "1e-400",
    "1e99999999999999999999",
    "0x1p3",
    "1_000",
    "+1",
    "--1",
    "1e",
    "e5",
    ".",
    "-",
    "00.5",
    "\u{2212}1",
    "\u{0661}\u{0662}",
    "\u{FEFF}",
    "\u{00A0}",
    "\u{0}",
    "\u{7f}",
    "é",
    "😀",
    "\u{10FFFF}",
    "\u{D7FF}",
    "\"",
    "\\",
    "\\u0000",
    "\\ud800",
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "\n",
    "\r\n",
    "\r",
    "null",
    "true",
    "\"t\"",
    "\"ddy\":1",
    "t,u,f\n",
    "t,u,f,ddy,y,t\n",
    ",,,,",
    "{}",
    "[]",
    "{\"t\":{\"t\":[[[[1]]]]}}",
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(Index, u8),
    Truncate(Index),
    Duplicate(Index, Index, Index),
    Insert(Index, Vec<u8>),
    Token(Index, &'static str),
    Overwrite(Index, &'static str),
    Digits(Index, usize),
    Unicode(Index, String),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => (any::<Index>(), 0u8..8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        1 => any::<Index>().prop_map(Mutation::Truncate),
        1 => (any::<Index>(), any::<Index>(), any::<Index>())
            .prop_map(|(a, b, c)| Mutation::Duplicate(a, b, c)),
        2 => (any::<Index>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(i, v)| Mutation::Insert(i, v)),
        3 => (any::<Index>(), prop::sample::select(TOKENS))
            .prop_map(|(i, t)| Mutation::Token(i, t)),
        2 => (any::<Index>(), prop::sample::select(TOKENS))
            .prop_map(|(i, t)| Mutation::Overwrite(i, t)),
        1 => (any::<Index>(), 300usize..2000).prop_map(|(i, n)| Mutation::Digits(i, n)),
        1 => (any::<Index>(), prop::collection::vec(any::<char>(), 1..6))
            .prop_map(|(i, c)| Mutation::Unicode(i, c.into_iter().collect())),
    ]
}

fn mutate(body: &mut Vec<u8>, m: &Mutation) {
    let n = body.len();
    match m {
        Mutation::Flip(i, bit) => {
            if n > 0 {
                body[i.index(n)] ^= 1 << bit;
            }
        }
        Mutation::Truncate(i) => body.truncate(i.index(n + 1)),
        Mutation::Duplicate(a, b, to) => {
            let (a, b) = (a.index(n + 1), b.index(n + 1));
            let span = body[a.min(b)..a.max(b)].to_vec();
            let to = to.index(n + 1);
            body.splice(to..to, span);
        }
        Mutation::Insert(i, v) => {
            let i = i.index(n + 1);
            body.splice(i..i, v.iter().copied());
        }
        Mutation::Token(i, t) => {
            let i = i.index(n + 1);
            body.splice(i..i, t.bytes());
        }
        Mutation::Overwrite(i, t) => {
            let i = i.index(n + 1);
            let end = (i + t.len()).min(n);
            body.splice(i..end, t.bytes());
        }
        Mutation::Digits(i, len) => {
            let i = i.index(n + 1);
            body.splice(i..i, std::iter::repeat_n(b'9', *len));
        }
        Mutation::Unicode(i, s) => {
            let i = i.index(n + 1);
            body.splice(i..i, s.bytes());
        }
    }
}

/// Field lists for the binary format: valid ones and broken ones.
fn fields() -> impl Strategy<Value = Option<String>> {
    prop_oneof![
        2 => Just(None),
        4 => (style()).prop_map(|st| Some(
            columns(&st).iter().map(|&c| NAMES[c]).collect::<Vec<_>>().join(",")
        )),
        1 => prop::sample::select(vec![
            "", ",", "t,u", "t,u,f,t", "T,U,F", " t , u , f ", "t,u,f,ddy,y,x", "t,,u,f",
            "t;u;f", "t,u,f,ddy,y,ddy", "\u{FEFF}t,u,f", "t,u,f\n",
        ])
        .prop_map(|s| Some(s.to_string())),
        1 => "[tufdy, ]{0,12}".prop_map(Some),
    ]
}

#[test]
fn random_bytes_are_refused_cleanly_in_any_chunking() {
    let strategy = (
        prop::sample::select(FORMATS.to_vec()),
        fields(),
        prop::collection::vec(any::<u8>(), 0..400),
        prop::collection::vec(any::<Index>(), 0..12),
    );
    fuzz(
        "random_bytes",
        60_000,
        strategy,
        |(format, fields, body, cuts)| {
            check_body(format, fields.as_deref(), &body, &cuts).map(|_| ())
        },
    );
}

#[test]
fn mutated_valid_bodies_are_parsed_or_refused_cleanly_in_any_chunking() {
    let strategy = (
        prop::sample::select(FORMATS.to_vec()),
        records(),
        style(),
        prop::collection::vec(mutation(), 1..6),
        prop::collection::vec(any::<Index>(), 0..12),
    );
    fuzz(
        "mutated_bodies",
        60_000,
        strategy,
        |(format, recs, st, mutations, cuts)| {
            let (mut body, fields, _) = render(format, &recs, &st);
            for m in &mutations {
                mutate(&mut body, m);
            }
            check_body(format, fields.as_deref(), &body, &cuts).map(|_| ())
        },
    );
}

// ---------------------------------------------------------------------------------------
// WebSocket frames.

#[test]
fn websocket_frames_parse_to_whole_records_or_are_refused_cleanly() {
    let frame = prop_oneof![
        // Whole records of random bits (NaN payloads included), then maybe broken.
        (prop::collection::vec(any::<u64>(), 0..40), any::<Index>()).prop_map(|(words, cut)| {
            let mut b: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            if cut.index(4) == 0 {
                // Truncate inside a record.
                let n = b.len();
                b.truncate(cut.index(n + 1));
            }
            b
        }),
        prop::collection::vec(any::<u8>(), 0..200),
    ];
    let strategy = (fields(), frame);
    fuzz("ws_frames", 60_000, strategy, |(fields, bytes)| {
        let result = parse_frame(fields.as_deref(), &bytes);
        // The same bytes through the streaming parser in one chunk.
        let stream = parse_chunks(Format::Binary, fields.as_deref(), &[&bytes]);
        match (&result, &stream.result) {
            (Ok(samples), Ok(())) => {
                prop_assert_eq!(keys(samples), keys(&stream.samples));
                let names: Vec<&str> = fields
                    .as_deref()
                    .unwrap_or("t,u,f,ddy")
                    .split(',')
                    .collect();
                let size = 8 * names.len();
                prop_assert_eq!(samples.len() * size, bytes.len());
                // Every value is the bits of its place in the frame.
                for (k, s) in samples.iter().enumerate() {
                    for (j, name) in names.iter().enumerate() {
                        let at = k * size + 8 * j;
                        let bits = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
                        let c = NAMES.iter().position(|n| *n == name.trim()).unwrap();
                        prop_assert_eq!(key(s)[c], Some(bits), "record {} field {}", k, name);
                    }
                }
            }
            (Err(e), Err(f)) => {
                check_error(e)?;
                prop_assert_eq!(e, f);
            }
            _ => prop_assert!(false, "parse_frame {result:?} but the parser {stream:?}"),
        }
        Ok(())
    });
}

// ---------------------------------------------------------------------------------------
// Through the router.

const PERIOD: f64 = 1e-4;

fn content_type(format: Format) -> &'static str {
    match format {
        Format::Json => "application/json",
        Format::Ndjson => "application/x-ndjson",
        Format::Csv => "text/csv",
        Format::Binary => "application/octet-stream",
    }
}

/// An HTTP body: a valid body of records on the axis's time grid (or off it), maybe
/// mutated, or random bytes.
#[derive(Debug, Clone)]
struct HttpCase {
    format: Format,
    /// A content type not in the list, instead of the format's.
    junk_type: Option<String>,
    /// Start time and step of the records, in periods; `None`: their own random `t`.
    grid: Option<(i64, Vec<u8>)>,
    recs: Vec<Rec>,
    style: Style,
    mutations: Vec<Mutation>,
    cuts: Vec<Index>,
    random: Option<Vec<u8>>,
    fields: Option<String>,
}

fn http_case() -> impl Strategy<Value = HttpCase> {
    (
        prop::sample::select(FORMATS.to_vec()),
        prop::option::weighted(0.05, "[a-z/+.-]{0,20}"),
        prop::option::weighted(
            0.8,
            (
                -5i64..5,
                prop::collection::vec(
                    prop_oneof![40 => Just(1u8), 1 => Just(0u8), 1 => Just(2u8), 1 => Just(150u8)],
                    40,
                ),
            ),
        ),
        prop::collection::vec(record(), 0..40),
        style(),
        prop::collection::vec(mutation(), 0..3),
        prop::collection::vec(any::<Index>(), 0..6),
        prop::option::weighted(0.15, prop::collection::vec(any::<u8>(), 0..200)),
        prop::option::weighted(0.05, fields()),
    )
        .prop_map(
            |(format, junk_type, grid, recs, style, mutations, cuts, random, fields)| HttpCase {
                format,
                junk_type,
                grid,
                recs,
                style,
                mutations,
                cuts,
                random,
                fields: fields.flatten(),
            },
        )
}

struct Client {
    app: axum::Router,
}

impl Client {
    async fn call(&self, req: Request<Body>) -> (StatusCode, Value) {
        let res = self.app.clone().oneshot(req).await.expect("infallible");
        let status = res.status();
        let bytes = axum::body::to_bytes(res.into_body(), 1 << 20)
            .await
            .expect("a body");
        let v = serde_json::from_slice(&bytes).unwrap_or_else(|_| {
            Value::String(format!("not JSON: {}", String::from_utf8_lossy(&bytes)))
        });
        (status, v)
    }

    async fn get(&self, path: &str) -> (StatusCode, Value) {
        self.call(Request::get(path).body(Body::empty()).unwrap())
            .await
    }

    async fn samples(&self, id: &str) -> u64 {
        let (status, v) = self.get(&format!("/v1/axes/{id}")).await;
        assert_eq!(status, StatusCode::OK, "{v}");
        v["samples"].as_u64().expect("samples")
    }
}

#[test]
fn posting_fuzzed_bodies_gets_2xx_or_4xx_with_a_json_error_and_the_service_stays_up() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let state = AppState::open(None).expect("an in-memory store");
    let client = Client {
        app: flexid::service::api::router(state),
    };
    let counter = Cell::new(0u64);
    let statuses = std::cell::RefCell::new(std::collections::BTreeMap::<u16, u64>::new());
    fuzz("http_samples", 20_000, http_case(), |case| {
        rt.block_on(async {
            let id = format!("fuzz-{}", counter.get());
            counter.set(counter.get() + 1);
            let create = serde_json::json!({"id": id, "sample_period_s": PERIOD});
            let (status, v) = client
                .call(
                    Request::post("/v1/axes")
                        .header("content-type", "application/json")
                        .body(Body::from(create.to_string()))
                        .unwrap(),
                )
                .await;
            prop_assert_eq!(status, StatusCode::CREATED, "{}", v);

            let mut recs = case.recs.clone();
            if let Some((start, steps)) = &case.grid {
                let mut k = *start;
                for (r, step) in recs.iter_mut().zip(steps.iter().cycle()) {
                    k += *step as i64;
                    r.0 = k as f64 * PERIOD;
                }
            }
            let (mut body, fields, _) = render(case.format, &recs, &case.style);
            for m in &case.mutations {
                mutate(&mut body, m);
            }
            if let Some(r) = &case.random {
                body = r.clone();
            }
            let fields = case.fields.clone().or(fields);
            let before = client.samples(&id).await;
            let mut req = Request::post(format!("/v1/axes/{id}/samples")).header(
                "content-type",
                case.junk_type
                    .as_deref()
                    .unwrap_or(content_type(case.format)),
            );
            // A field list no HTTP client could send (control characters) is left out.
            if let Some(f) = fields
                .as_ref()
                .and_then(|f| axum::http::HeaderValue::from_bytes(f.as_bytes()).ok())
            {
                req = req.header("x-flexid-fields", f);
            }
            // The body as a stream of the random chunks.
            let chunks: Vec<Result<Vec<u8>, std::io::Error>> = split(&body, &case.cuts)
                .into_iter()
                .map(|c| Ok(c.to_vec()))
                .collect();
            let req = req
                .body(Body::from_stream(futures_util::stream::iter(chunks)))
                .unwrap();
            let (status, v) = client.call(req).await;
            *statuses.borrow_mut().entry(status.as_u16()).or_default() += 1;
            let after = client.samples(&id).await;
            if status.is_success() {
                let accepted = v["accepted"].as_u64();
                prop_assert_eq!(accepted, Some(after - before), "{}", v);
            } else {
                prop_assert!(status.is_client_error(), "status {} {}", status, v);
                for field in ["error", "detail"] {
                    let text = v[field].as_str().unwrap_or("");
                    prop_assert!(!text.trim().is_empty(), "empty '{}' in {}", field, v);
                }
                if case.junk_type.is_some() {
                    prop_assert_eq!(status, StatusCode::UNSUPPORTED_MEDIA_TYPE);
                }
                let batch = case.junk_type.is_some() || case.format.is_batch();
                if batch {
                    prop_assert_eq!(after, before, "a refused batch changed the axis: {}", v);
                } else {
                    // A stream says how many it applied (when it got to the pipeline).
                    let accepted = v["accepted"].as_u64().unwrap_or(0);
                    prop_assert_eq!(after - before, accepted, "{}", v);
                }
            }
            let (status, v) = client.get("/healthz").await;
            prop_assert_eq!(status, StatusCode::OK, "{}", v);
            let (status, _) = client
                .call(
                    Request::delete(format!("/v1/axes/{id}"))
                        .body(Body::empty())
                        .unwrap(),
                )
                .await;
            prop_assert!(status.is_success());
            Ok::<(), TestCaseError>(())
        })
    });
    let statuses = statuses.into_inner();
    println!("http_samples: statuses {statuses:?}");
    // The cases reach the pipeline: some are applied, some refused by it (422).
    assert!(statuses.get(&200).copied().unwrap_or(0) > 0, "{statuses:?}");
    assert!(statuses.get(&422).copied().unwrap_or(0) > 0, "{statuses:?}");
    assert!(statuses.get(&400).copied().unwrap_or(0) > 0, "{statuses:?}");
}

// ---------------------------------------------------------------------------------------
// A stateful sequence on one axis.

/// One step of a sequence.
#[derive(Debug, Clone)]
enum Op {
    /// A batch of `n` records: the first `start` periods after the axis's last sample (a
    /// new axis: at `start` periods), then one period apart but for `gap` (`(i, k)`: record
    /// `i` comes `k` periods after the one before).
    Post {
        format: Format,
        n: usize,
        start: i64,
        gap: Option<(usize, i64)>,
        seed: u64,
    },
    Delete,
    Create,
    /// A restart of the service on the same store: after its shutdown's snapshots
    /// (`clean`), or as after a crash.
    Restart {
        clean: bool,
    },
}

/// Periods between two records: mostly the next sample; bridged gaps, long gaps, a repeat,
/// a step back.
fn step() -> impl Strategy<Value = i64> {
    prop_oneof![
        12 => Just(1i64),
        2 => 2i64..8,
        1 => 200i64..3000,
        1 => Just(0i64),
        1 => -5i64..0,
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        10 => (
            prop::sample::select(FORMATS.to_vec()),
            0usize..300,
            step(),
            prop::option::weighted(0.3, (0usize..300, step())),
            any::<u64>(),
        )
            .prop_map(|(format, n, start, gap, seed)| Op::Post {
                format,
                n,
                start,
                gap,
                seed,
            }),
        1 => Just(Op::Delete),
        1 => Just(Op::Create),
        2 => any::<bool>().prop_map(|clean| Op::Restart { clean }),
    ]
}

/// The longest gap bridged, in missing samples (`AxisConfig::max_bridge_samples`'s default).
const MAX_BRIDGE: i64 = 100;

/// What the axis must hold.
#[derive(Debug, Default)]
struct Model {
    exists: bool,
    samples: u64,
    /// Time of the last sample, in periods.
    last_k: Option<i64>,
    /// The last acknowledged snapshot's samples: what a crash keeps at least.
    acked: u64,
}

/// Moderate readings of a parked axis, from `seed`.
fn readings(seed: u64, i: usize) -> (f64, f64, f64) {
    let h =
        (seed ^ (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    let x = (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
    (0.4 + 1e-6 * x, 20.0 * x, 0.5 * x)
}

struct Service {
    state: std::sync::Arc<AppState>,
    client: Client,
}

fn open(db: &std::path::Path) -> Service {
    let state = AppState::open(Some(db)).expect("the store");
    let client = Client {
        app: flexid::service::api::router(state.clone()),
    };
    Service { state, client }
}

/// The axis's `(samples, t)` from its parameters; `None` where it does not exist.
async fn held(c: &Client) -> Option<(u64, Option<f64>)> {
    let (status, v) = c.get("/v1/axes/s/parameters").await;
    if status == StatusCode::NOT_FOUND {
        return None;
    }
    assert_eq!(status, StatusCode::OK, "{v}");
    Some((v["samples"].as_u64().expect("samples"), v["t"].as_f64()))
}

async fn create_axis(c: &Client) -> (StatusCode, Value) {
    let body = serde_json::json!({"id": "s", "sample_period_s": PERIOD});
    c.call(
        Request::post("/v1/axes")
            .header("content-type", "application/json")
            .body(Body::from(body.to_string()))
            .unwrap(),
    )
    .await
}

thread_local! {
    /// What the sequences did, by kind: to show that they did it.
    static SEEN: std::cell::RefCell<std::collections::BTreeMap<&'static str, u64>> =
        Default::default();
}

fn seen(what: &'static str) {
    SEEN.with(|s| *s.borrow_mut().entry(what).or_default() += 1);
}

/// Runs `ops` on a fresh store, checking each answer against the model.
async fn sequence(ops: &[Op], db: &std::path::Path) -> Result<(), TestCaseError> {
    let mut svc = open(db);
    let mut m = Model::default();
    let (status, v) = create_axis(&svc.client).await;
    prop_assert_eq!(status, StatusCode::CREATED, "{}", v);
    m.exists = true;
    for (i, op) in ops.iter().enumerate() {
        match op {
            Op::Post {
                format,
                n,
                start,
                gap,
                seed,
            } => {
                let mut k = m.last_k.unwrap_or(0) + start;
                let mut recs: Vec<Rec> = vec![];
                // The first record refused (a repeated time or a step back), and the gaps
                // before it: bridged (up to MAX_BRIDGE missing samples) or restarts.
                let mut first_bad = None;
                let (mut bridged, mut restarts) = (0u64, 0u64);
                let mut count_gap = |dk: i64| {
                    if dk - 1 > MAX_BRIDGE {
                        restarts += 1;
                    } else if dk > 1 {
                        bridged += 1;
                    }
                };
                if m.last_k.is_some() && *n > 0 {
                    if *start < 1 {
                        first_bad = Some(0);
                    } else {
                        count_gap(*start);
                    }
                }
                for j in 0..*n {
                    if j > 0 {
                        let dk = match gap {
                            Some((at, dk)) if *at == j => *dk,
                            _ => 1,
                        };
                        if first_bad.is_none() {
                            if dk < 1 {
                                first_bad = Some(j);
                            } else {
                                count_gap(dk);
                            }
                        }
                        k += dk;
                    }
                    let (u, f, ddy) = readings(*seed, j);
                    recs.push((k as f64 * PERIOD, u, f, Some(ddy), None));
                }
                let st = Style {
                    order: vec![0, 1, 2, 3, 4],
                    crlf: false,
                    spaces: false,
                    trailing_newline: true,
                    optional: [true, false],
                };
                let (body, fields, _) = render(*format, &recs, &st);
                let mut req = Request::post("/v1/axes/s/samples")
                    .header("content-type", content_type(*format));
                if let Some(f) = fields {
                    req = req.header("x-flexid-fields", f);
                }
                let (status, v) = svc.client.call(req.body(Body::from(body)).unwrap()).await;
                if !m.exists {
                    prop_assert_eq!(status, StatusCode::NOT_FOUND, "op {}: {}", i, v);
                    continue;
                }
                seen(if status.is_success() {
                    "batch applied"
                } else {
                    "batch refused"
                });
                if !status.is_success() {
                    // Refused cleanly; a batch changes nothing, a stream applies the records
                    // before the one refused and says so.
                    prop_assert!(status.is_client_error(), "op {}: {} {}", i, status, v);
                    // Only a repeated time or a step back, or an empty body, is refused.
                    prop_assert!(
                        first_bad.is_some() || *n == 0,
                        "op {}: a valid continuation refused: {} {}",
                        i,
                        status,
                        v
                    );
                    let applied = match first_bad {
                        Some(j) if !format.is_batch() => j,
                        _ => 0,
                    };
                    prop_assert_eq!(
                        v["accepted"].as_u64().unwrap_or(0),
                        applied as u64,
                        "op {}: {}",
                        i,
                        v
                    );
                    if applied > 0 {
                        m.samples += applied as u64;
                        m.last_k = Some((recs[applied - 1].0 / PERIOD).round() as i64);
                    }
                } else if first_bad.is_some() {
                    prop_assert!(
                        false,
                        "op {}: a repeated time or a step back accepted: {}",
                        i,
                        v
                    );
                } else {
                    prop_assert_eq!(v["accepted"].as_u64(), Some(*n as u64), "op {}: {}", i, v);
                    prop_assert_eq!(
                        (
                            v["gaps_bridged"].as_u64().unwrap_or(0),
                            v["restarts"].as_u64().unwrap_or(0)
                        ),
                        (bridged, restarts),
                        "op {}: gaps {}",
                        i,
                        v
                    );
                    if v["gaps_bridged"].as_u64().unwrap_or(0) > 0 {
                        seen("gap bridged");
                    }
                    if v["restarts"].as_u64().unwrap_or(0) > 0 {
                        seen("long gap");
                    }
                    m.samples += *n as u64;
                    if *n > 0 {
                        m.last_k = Some(k);
                    }
                    m.acked = m.acked.max(v["snapshot_samples"].as_u64().unwrap_or(0));
                    prop_assert_eq!(v["samples"].as_u64(), Some(m.samples), "op {}: {}", i, v);
                }
            }
            Op::Delete => {
                let (status, v) = svc
                    .client
                    .call(Request::delete("/v1/axes/s").body(Body::empty()).unwrap())
                    .await;
                let want = if m.exists {
                    StatusCode::NO_CONTENT
                } else {
                    StatusCode::NOT_FOUND
                };
                prop_assert_eq!(status, want, "op {}: {}", i, v);
                seen("delete");
                m = Model::default();
            }
            Op::Create => {
                let (status, v) = create_axis(&svc.client).await;
                let want = if m.exists {
                    StatusCode::CONFLICT
                } else {
                    StatusCode::CREATED
                };
                prop_assert_eq!(status, want, "op {}: {}", i, v);
                m.exists = true;
            }
            Op::Restart { clean } => {
                seen(if *clean {
                    "clean restart"
                } else {
                    "crash restart"
                });
                if *clean {
                    prop_assert!(svc.state.snapshot_all().is_empty(), "op {}: snapshot", i);
                }
                drop(svc);
                svc = open(db);
                let got = held(&svc.client).await;
                prop_assert_eq!(got.is_some(), m.exists, "op {}: after restart {:?}", i, got);
                if let Some((samples, t)) = got {
                    if *clean {
                        prop_assert_eq!(samples, m.samples, "op {}: clean restart", i);
                    } else {
                        // At or past every acknowledged snapshot, never past what was applied.
                        prop_assert!(
                            (m.acked..=m.samples).contains(&samples),
                            "op {}: crash restart at {} samples, acknowledged {}, applied {}",
                            i,
                            samples,
                            m.acked,
                            m.samples
                        );
                    }
                    if samples == m.samples {
                        let want = m.last_k.map(|k| k as f64 * PERIOD);
                        prop_assert!(
                            t == want || t.zip(want).is_some_and(|(a, b)| (a - b).abs() < 1e-12),
                            "op {}: last t {:?} against {:?}",
                            i,
                            t,
                            want
                        );
                    } else {
                        seen("crash lost unsnapshotted samples");
                        m.samples = samples;
                        m.last_k = t.map(|t| (t / PERIOD).round() as i64);
                    }
                }
            }
        }
        if m.exists {
            let got = held(&svc.client).await;
            prop_assert_eq!(got.map(|g| g.0), Some(m.samples), "op {}: {:?}", i, op);
        }
    }
    Ok(())
}

#[test]
fn sequences_of_batches_gaps_deletes_and_restarts_keep_the_axis_as_the_model_says() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = std::env::temp_dir().join(format!("flexid-fuzz-seq-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let counter = Cell::new(0u64);
    fuzz(
        "sequences",
        200,
        prop::collection::vec(op(), 1..24),
        |ops| {
            let db = dir.join(format!("{}.db", counter.get()));
            counter.set(counter.get() + 1);
            let result = rt.block_on(sequence(&ops, &db));
            for ext in ["", "-wal", "-shm"] {
                let _ = std::fs::remove_file(format!("{}{ext}", db.display()));
            }
            result
        },
    );
    let _ = std::fs::remove_dir_all(&dir);
    let seen = SEEN.with(|s| s.borrow().clone());
    println!("sequences: {seen:?}");
    for what in [
        "batch applied",
        "batch refused",
        "gap bridged",
        "long gap",
        "delete",
        "clean restart",
        "crash restart",
    ] {
        assert!(
            seen.get(what).copied().unwrap_or(0) > 0,
            "no {what}: {seen:?}"
        );
    }
}

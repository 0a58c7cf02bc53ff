//! The one reader of text recordings (`flexid::exchange::CsvReader`): real exports read
//! as they are. Each case states what the text holds and what must come out.

use flexid::Sample;
use flexid::exchange::{ColumnMap, CsvError, CsvReader, Field, Note, SampleReader};

/// Reads `text` whole with `map`: the samples, the notes, and the error if any.
fn read(text: &str, map: Option<&str>) -> (Vec<Sample>, Vec<Note>, Result<(), CsvError>) {
    read_in_chunks(text.as_bytes(), map, usize::MAX)
}

fn read_in_chunks(
    text: &[u8],
    map: Option<&str>,
    chunk: usize,
) -> (Vec<Sample>, Vec<Note>, Result<(), CsvError>) {
    let map = map.map(|m| m.parse::<ColumnMap>().unwrap());
    let mut r = CsvReader::new(map);
    let mut out = Vec::new();
    let mut result = Ok(());
    for c in text.chunks(chunk.max(1)) {
        result = r.feed(c, &mut out);
        if result.is_err() {
            break;
        }
    }
    if result.is_ok() {
        result = r.finish(&mut out);
    }
    (out, r.notes().to_vec(), result)
}

fn sample(t: f64, u: f64, f: f64, ddy: Option<f64>) -> Sample {
    Sample {
        t,
        u,
        f,
        ddy,
        y: None,
    }
}

#[test]
fn the_shipped_emps_file_is_read_with_the_mapping() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/emps/emps_estimation.csv"
    );
    let map: ColumnMap = "t=t_s,u=qm_m,f=vir_V*35.15".parse().unwrap();
    let r = SampleReader::with_columns(std::fs::File::open(path).unwrap(), Some(map)).unwrap();
    assert!(!r.has_ddy() && !r.has_y());
    assert_eq!(r.notes(), [Note::Ignored(vec!["qg_m".into()])]);
    let s = r.read_all().unwrap();
    // 24841 rows (the README), the first two as in the file.
    assert_eq!(s.len(), 24841);
    assert_eq!(s[0], sample(0.0, 7.45e-06, 2.538628089 * 35.15, None));
    assert_eq!(
        s[1],
        sample(0.001000024058, 1.43e-05, 2.624835044 * 35.15, None)
    );
    // Without the mapping the file says what it has.
    let e = SampleReader::new(std::fs::File::open(path).unwrap())
        .err()
        .unwrap();
    assert_eq!(
        e.to_string(),
        "missing column 't' (the header has: t_s, qm_m, qg_m, vir_V)"
    );
}

/// A TwinCAT-style export: `;`, decimal commas, units in brackets, CRLF, a trailing `;`.
const TWINCAT: &str = "Zeit [ms];Lage [mm];Kraft [N];Beschl [m/s^2];Status;\r\n\
                       0;12,5;-3,25;0,125;OK;\r\n\
                       0,1;12,625;-3;;OK;\r\n\
                       \r\n\
                       0,2;-0,5;1,5E2;-1;OK;\r\n";

fn twincat_samples() -> Vec<Sample> {
    vec![
        sample(0.0, 12.5e-3, -3.25, Some(0.125)),
        sample(0.1e-3, 12.625e-3, -3.0, None),
        sample(0.2e-3, -0.5e-3, 150.0, Some(-1.0)),
    ]
}

fn close(a: &[Sample], b: &[Sample]) -> bool {
    let near = |x: f64, y: f64| (x - y).abs() <= 1e-15 * x.abs().max(y.abs());
    a.len() == b.len()
        && a.iter().zip(b).all(|(a, b)| {
            near(a.t, b.t)
                && near(a.u, b.u)
                && near(a.f, b.f)
                && a.ddy.is_some() == b.ddy.is_some()
                && a.ddy.zip(b.ddy).is_none_or(|(x, y)| near(x, y))
        })
}

#[test]
fn a_twincat_style_export_with_decimal_commas_and_mm_is_read_in_si() {
    let map = "t=Zeit,u=Lage,f=Kraft,ddy=Beschl";
    let (s, notes, result) = read(TWINCAT, Some(map));
    result.unwrap();
    assert!(close(&s, &twincat_samples()), "{s:?}");
    assert_eq!(
        notes,
        [
            Note::Converted {
                field: Field::T,
                header: "Zeit [ms]".into(),
                unit: "ms"
            },
            Note::Converted {
                field: Field::U,
                header: "Lage [mm]".into(),
                unit: "mm"
            },
            Note::Delimiter(';'),
            Note::Ignored(vec!["Status".into()]),
            Note::DecimalComma { line: 2 },
        ]
    );
    // The units given in the mapping instead (the header without brackets): the same.
    let plain = TWINCAT
        .replace(" [ms]", "")
        .replace(" [mm]", "")
        .replace(" [N]", "")
        .replace(" [m/s^2]", "");
    let (s, _, result) = read(&plain, Some("t=Zeit[ms],u=Lage[mm],f=Kraft[N],ddy=Beschl"));
    result.unwrap();
    assert!(close(&s, &twincat_samples()), "{s:?}");
    // Any chunking, down to single bytes, reads the same.
    for chunk in [1, 2, 5, 17] {
        let (c, n, r) = read_in_chunks(TWINCAT.as_bytes(), Some(map), chunk);
        r.unwrap();
        assert_eq!(
            (c, n.len()),
            (read(TWINCAT, Some(map)).0, 5),
            "chunk {chunk}"
        );
    }
    // PLC variable names with brackets: quoted in the mapping, taken as written.
    let plc = "MAIN.t;GVL.aPos[1];GVL.aPos[2];GVL.fF\n0;1,5;9;2\n";
    let (s, _, r) = read(plc, Some("t=MAIN.t,u=\"GVL.aPos[1]\"[mm],f=GVL.fF"));
    r.unwrap();
    assert_eq!(s, [sample(0.0, 1.5e-3, 2.0, None)]);
    // Tab-separated works the same way.
    let tabs = TWINCAT.replace(';', "\t");
    let (s, notes, result) = read(&tabs, Some(map));
    result.unwrap();
    assert!(close(&s, &twincat_samples()) && notes.contains(&Note::Delimiter('\t')));
}

#[test]
fn an_upper_case_header_and_a_quoted_header_with_a_bom() {
    let want = vec![
        sample(0.0, 1e-3, 2.0, Some(0.5)),
        sample(1e-4, 2e-3, 3.0, None),
    ];
    let (s, notes, r) = read("T,U,F,DDY\n0,1e-3,2,0.5\n1e-4,2e-3,3,\n", None);
    r.unwrap();
    assert_eq!((s.as_slice(), notes.len()), (want.as_slice(), 0));
    let text = "\u{feff}\"t\",\"u\",\"f\",\"ddy\"\r\n0,\"1e-3\",2,0.5\r\n1e-4,2e-3,3,\"\"\r\n";
    for chunk in [1, 2, 3, 1000] {
        let (s, _, r) = read_in_chunks(text.as_bytes(), None, chunk);
        r.unwrap();
        assert_eq!(s, want, "chunk {chunk}");
    }
    // A header name with a delimiter and quotes inside its quotes.
    let (s, notes, r) = read("\"pos, \"\"raw\"\"\",t,u,f\n\"1,5\",0,1,2\n", Some("u=u"));
    r.unwrap();
    assert_eq!(s, [sample(0.0, 1.0, 2.0, None)]);
    assert_eq!(notes, [Note::Ignored(vec!["pos, \"raw\"".into()])]);
}

#[test]
fn nan_and_infinities_are_refused_with_their_record() {
    for (text, record, line, column) in [
        ("t,u,f\n0,1,2\n1e-4,NaN,2\n", 1, 3, "u"),
        ("t,u,f\n\n0,1,inf\n", 0, 3, "f"),
        ("t,u,f,ddy\n0,1,2,3\n1,1,2,-Infinity\n", 1, 3, "ddy"),
        ("t,u,f\n0,1,2\n1,2,3\n2,1e400,2\n", 2, 4, "u"),
    ] {
        let (s, _, r) = read(text, None);
        assert_eq!(s.len(), record, "{text}");
        let e = r.unwrap_err();
        assert_eq!(e.record(), Some(record), "{text}");
        assert!(
            matches!(&e, CsvError::NotFinite { line: l, column: c, .. } if *l == line && c == column),
            "{text}: {e}"
        );
    }
    // Finite as written, infinite once scaled.
    let (_, _, r) = read("t,u,v\n0,1,1e300\n", Some("f=v*1e10"));
    assert_eq!(
        r.unwrap_err().to_string(),
        "record 0 (line 2), column 'v': '1e300' is not finite"
    );
}

#[test]
fn unknown_columns_are_noted_and_missing_ones_list_the_header() {
    let (s, notes, r) = read("t,u,qg_m,f,,Comment\n0,1,x,2,,text\n", None);
    r.unwrap();
    assert_eq!(s, [sample(0.0, 1.0, 2.0, None)]);
    assert_eq!(
        notes,
        [Note::Ignored(vec!["qg_m".into(), "Comment".into()])]
    );
    assert_eq!(notes[0].to_string(), "ignored columns: qg_m, Comment");
    let (_, _, r) = read("time;pos;force\n", Some("t=time,u=qm_m"));
    assert_eq!(
        r.unwrap_err().to_string(),
        "missing column 'qm_m' for u (the header has: time, pos, force)"
    );
    // A mapped optional column must be there.
    let (_, _, r) = read("t,u,f\n0,1,2\n", Some("ddy=acc"));
    assert!(
        matches!(
            r,
            Err(CsvError::MissingColumn {
                field: Field::Ddy,
                ..
            })
        ),
        "{r:?}"
    );
}

#[test]
fn ambiguous_headers_and_numbers_are_refused() {
    let err = |text: &str, map: Option<&str>| read(text, map).2.unwrap_err().to_string();
    assert_eq!(err("t,u,f,T\n", None), "columns 't' and 'T' both give t");
    assert_eq!(
        err("t,u [mm],f\n", Some("u=u[um]")),
        "column 'u [mm]': the mapping says um, the header says mm"
    );
    assert_eq!(
        err("t,u,f [V]\n", None),
        "column 'f [V]': 'V' is not a unit of f (use N, kN, or map it with a scale: f=...*factor)"
    );
    // ... which a scale settles: the column is read as written, times the scale.
    let (s, notes, r) = read("t,u,f [V]\n0,1,2\n", Some("f=f*35.15"));
    r.unwrap();
    assert_eq!(s[0].f, 2.0 * 35.15);
    assert!(matches!(
        notes[0],
        Note::ScaledAsWritten {
            field: Field::F,
            ..
        }
    ));
    // Thousands separators are not guessed at.
    assert_eq!(
        err("t;u;f\n0;1.234,5;2\n", None),
        "record 0 (line 2), column 'u': '1.234,5' is not a number"
    );
    // A comma in a comma-separated file is a delimiter: the count is off.
    assert_eq!(
        err("t,u,f\n0,1,5,2\n", None),
        "record 0 (line 2): 4 fields, the header has 3"
    );
    assert_eq!(
        err("t,u,f\n0,,2\n", None),
        "record 0 (line 2), column 'u': empty (required)"
    );
    assert_eq!(
        err("", None),
        "no header line (need t,u,f and optionally ddy,y)"
    );
    let (_, _, r) = read_in_chunks(b"t,u,f\n0,1,\xff\n", None, 4);
    assert_eq!(r.unwrap_err(), CsvError::NotUtf8 { record: 0, line: 2 });
}

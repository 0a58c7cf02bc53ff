//! The service's body parsers (`service::ingest`) without HTTP: the CSV body goes through
//! the exchange reader, and every parse error keeps the wire code it had.

use flexid::Sample;
use flexid::exchange::{ColumnMap, CsvError, Note};
use flexid::service::error::ApiError;
use flexid::service::ingest::{BodyParser, Format, ParseError, ParseErrorKind, Parser};

/// The service's CSV parser is the exchange reader: NaN refused with its record (and
/// 422 `non_finite` on the wire), unknown columns noted, a mapping honoured.
#[test]
fn csv_bodies_refuse_nan_with_the_record_and_note_unknown_columns() {
    let body = b"\xef\xbb\xbf\"T\";\"U\";\"F\";extra\n0;1,5;2;x\n1e-4;NaN;2;x\n";
    for chunk in [1, 3, 1000] {
        let mut p = BodyParser::new(Format::Csv, None, None).unwrap();
        let mut out = Vec::new();
        let e = body
            .chunks(chunk)
            .try_for_each(|c| p.feed(c, &mut out))
            .and_then(|()| p.finish(&mut out))
            .unwrap_err();
        assert_eq!(out.len(), 1, "chunk {chunk}");
        assert_eq!(out[0].u, 1.5);
        assert_eq!(e.record(), Some(1));
        assert!(
            matches!(e.kind(), ParseErrorKind::Csv(CsvError::NotFinite { .. })),
            "{e}"
        );
        assert_eq!(
            p.notes(),
            [
                Note::Delimiter(';'),
                Note::Ignored(vec!["extra".into()]),
                Note::DecimalComma { line: 2 },
            ]
        );
        let api = ApiError::from(e);
        assert_eq!(
            (api.status.as_u16(), api.error.as_str(), api.index),
            (422, "non_finite", Some(1))
        );
        assert_eq!(
            api.detail,
            "CSV body: record 1 (line 3), column 'U': 'NaN' is not finite"
        );
    }
    let map: ColumnMap = "t=time[ms],u=pos[mm],f=F".parse().unwrap();
    let mut p = BodyParser::new(Format::Csv, None, Some(map)).unwrap();
    let mut out = Vec::new();
    p.feed(b"time,pos,F\n2,3,4\n", &mut out).unwrap();
    p.finish(&mut out).unwrap();
    assert_eq!((out[0].t, out[0].u, out[0].f), (2e-3, 3e-3, 4.0));
}

/// Every kind keeps the wire code it had.
#[test]
fn parse_errors_keep_their_wire_codes() {
    let code = |format: Format, fields: Option<&str>, body: &[u8]| {
        let e = parse_in_chunks_with(format, fields, body).unwrap_err();
        (e.status.as_u16(), e.error.as_str(), e.index)
    };
    for (format, fields, body, want) in [
        (Format::Csv, None, &b"t,u\n"[..], (400, "bad_request", None)),
        (Format::Csv, None, b"t,u,f,t\n", (400, "bad_request", None)),
        (Format::Csv, None, b"", (400, "bad_request", None)),
        (
            Format::Csv,
            None,
            b"t,u,f\n0,1,\xff\n",
            (400, "bad_request", Some(0)),
        ),
        (
            Format::Csv,
            None,
            b"t,u,f\n0,1,2\n1,x,2\n",
            (400, "malformed_record", Some(1)),
        ),
        (
            Format::Csv,
            None,
            b"t,u,f\n0,,2\n",
            (400, "malformed_record", Some(0)),
        ),
        (
            Format::Csv,
            None,
            b"t,u,f\n0,1\n",
            (400, "malformed_record", Some(0)),
        ),
        (
            Format::Csv,
            None,
            b"t,u,f\n0,1,inf\n",
            (422, "non_finite", Some(0)),
        ),
        (
            Format::Ndjson,
            None,
            b"{\"t\":0,\"u\":0,\"f\":0}\n\xff\n",
            (400, "bad_request", Some(1)),
        ),
        (
            Format::Ndjson,
            None,
            b"{\"t\":0}\n",
            (400, "malformed_record", Some(0)),
        ),
        (Format::Json, None, b"{}", (400, "malformed_body", None)),
        (
            Format::Binary,
            Some("t,u,x"),
            b"",
            (400, "bad_request", None),
        ),
        (
            Format::Binary,
            None,
            &[0u8; 9],
            (400, "malformed_record", Some(0)),
        ),
    ] {
        assert_eq!(
            code(format, fields, body),
            want,
            "{format:?} {:?}",
            String::from_utf8_lossy(body)
        );
    }
}

fn parse_in_chunks_with(
    format: Format,
    fields: Option<&str>,
    body: &[u8],
) -> Result<Vec<Sample>, ApiError> {
    let mut p = Parser::new(format, fields)?;
    let mut out = Vec::new();
    p.feed(body, &mut out)?;
    p.finish(&mut out)?;
    Ok(out)
}

#[test]
fn a_bad_column_mapping_is_a_bad_request() {
    let e = ParseError::from("u=X[V]".parse::<ColumnMap>().unwrap_err());
    let api = ApiError::from(e);
    assert_eq!(
        (api.status.as_u16(), api.error.as_str()),
        (400, "bad_request")
    );
    assert_eq!(
        api.detail,
        "column mapping: 'u=X[V]': 'V' is not a unit of length (use m, mm, um, µm, nm)"
    );
}

/// Issue 13's contract: an optional `tooth_hz` field or column in every ingestion format is
/// accepted (not noted as unknown, not refused) and the samples are those without it.
#[test]
fn tooth_hz_is_accepted_in_every_format() {
    let expect = |out: &[Sample]| {
        assert_eq!(out.len(), 2);
        assert_eq!(
            (out[1].t, out[1].u, out[1].f, out[1].ddy),
            (1e-4, 2.0, 3.0, Some(4.0))
        );
    };
    let json = br#"[{"t":0,"u":1,"f":2,"ddy":3,"tooth_hz":200},{"t":1e-4,"u":2,"f":3,"ddy":4,"tooth_hz":200.5}]"#;
    expect(&parse_in_chunks_with(Format::Json, None, json).unwrap());
    let ndjson = b"{\"t\":0,\"u\":1,\"f\":2,\"ddy\":3,\"tooth_hz\":200}\n{\"t\":1e-4,\"u\":2,\"f\":3,\"ddy\":4}\n";
    expect(&parse_in_chunks_with(Format::Ndjson, None, ndjson).unwrap());
    let mut binary = Vec::new();
    for rec in [[0.0f64, 1.0, 2.0, 3.0, 200.0], [1e-4, 2.0, 3.0, 4.0, 200.0]] {
        rec.iter()
            .for_each(|v| binary.extend_from_slice(&v.to_le_bytes()));
    }
    expect(&parse_in_chunks_with(Format::Binary, Some("t,u,f,ddy,tooth_hz"), &binary).unwrap());
    let mut p = BodyParser::new(Format::Csv, None, None).unwrap();
    let mut out = Vec::new();
    p.feed(
        b"t,u,f,ddy,tooth_hz\n0,1,2,3,200\n1e-4,2,3,4,200\n",
        &mut out,
    )
    .unwrap();
    p.finish(&mut out).unwrap();
    expect(&out);
    assert!(p.notes().is_empty(), "{:?}", p.notes());
}

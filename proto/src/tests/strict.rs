//! Strict decoding and decoder selection.

use super::golden::{ACTION_BINCODE, STATE_BINCODE, STATE_JSON};
use super::*;

#[test]
fn trailing_bytes_are_rejected() {
    let mut b = STATE_BINCODE.to_vec();
    b.push(0);
    assert_eq!(
        decode::<StateMsg>(&b, Format::Bincode),
        Err(DecodeError::TrailingBytes { extra: 1 })
    );
    let mut b = ACTION_BINCODE.to_vec();
    b.extend_from_slice(&[1, 2, 3]);
    assert_eq!(
        decode::<ActionMsg>(&b, Format::Bincode),
        Err(DecodeError::TrailingBytes { extra: 3 })
    );
    assert_eq!(
        DecodeError::TrailingBytes { extra: 1 }.error_code(),
        ErrorCode::Malformed
    );

    let json = format!("{STATE_JSON} {{}}");
    assert!(matches!(
        decode::<StateMsg>(json.as_bytes(), Format::Json),
        Err(DecodeError::Malformed(_))
    ));
    let json = format!("{STATE_JSON}x");
    assert!(matches!(
        decode::<StateMsg>(json.as_bytes(), Format::Json),
        Err(DecodeError::Malformed(_))
    ));
    // Trailing whitespace is not content.
    let json = format!(" {STATE_JSON}\n");
    assert_eq!(
        decode::<StateMsg>(json.as_bytes(), Format::Json).unwrap(),
        golden_state()
    );
}

#[test]
fn truncated_input_is_rejected() {
    for n in 0..STATE_BINCODE.len() {
        let r = decode::<StateMsg>(&STATE_BINCODE[..n], Format::Bincode);
        assert!(matches!(r, Err(DecodeError::Malformed(_))), "{n}: {r:?}");
    }
    for n in 0..ACTION_BINCODE.len() {
        let r = decode::<ActionMsg>(&ACTION_BINCODE[..n], Format::Bincode);
        assert!(matches!(r, Err(DecodeError::Malformed(_))), "{n}: {r:?}");
    }
    for n in 0..STATE_JSON.len() {
        let r = decode::<StateMsg>(&STATE_JSON.as_bytes()[..n], Format::Json);
        assert!(matches!(r, Err(DecodeError::Malformed(_))), "{n}: {r:?}");
    }
}

#[test]
fn bogus_lengths_and_tags_are_rejected() {
    // len(x) claims 2^60 elements: refused without allocating.
    let mut b = STATE_BINCODE.to_vec();
    b[16..24].copy_from_slice(&(1u64 << 60).to_le_bytes());
    assert!(matches!(
        decode::<StateMsg>(&b, Format::Bincode),
        Err(DecodeError::Malformed(_))
    ));
    // len(x) = 5 with only 4 present.
    let mut b = STATE_BINCODE.to_vec();
    b[16] = 5;
    assert!(matches!(
        decode::<StateMsg>(&b, Format::Bincode),
        Err(DecodeError::Malformed(_))
    ));
    // status = 5 does not exist.
    let mut b = ACTION_BINCODE.to_vec();
    b[16] = 5;
    assert!(matches!(
        decode::<ActionMsg>(&b, Format::Bincode),
        Err(DecodeError::Malformed(_))
    ));
    // Option tag 2 does not exist.
    let opt = encode(&Some(7u32), Format::Bincode);
    assert_eq!(opt, [1, 7, 0, 0, 0]);
    assert!(decode::<Option<u32>>(&[2, 7, 0, 0, 0], Format::Bincode).is_err());
    // Invalid UTF-8 in a string.
    assert!(decode::<String>(&[1, 0, 0, 0, 0, 0, 0, 0, 0xff], Format::Bincode).is_err());
    assert_eq!(
        decode::<String>(&[1, 0, 0, 0, 0, 0, 0, 0, b'a'], Format::Bincode).unwrap(),
        "a"
    );
    // bool must be 0 or 1.
    assert!(decode::<bool>(&[2], Format::Bincode).is_err());
}

#[test]
fn unknown_json_fields_are_rejected() {
    type Check = fn(&[u8]) -> bool;
    let cases: [(&str, Check); 6] = [
        (r#"{"seq":1,"t":0.0,"x":[],"q":0,"extra":1}"#, |b| {
            decode::<StateMsg>(b, Format::Json).is_err()
        }),
        (r#"{"version":1,"model":"m","modle":"x"}"#, |b| {
            decode::<CreateRequest>(b, Format::Json).is_err()
        }),
        (r#"{"key":"a","value":1,"note":""}"#, |b| {
            decode::<Param>(b, Format::Json).is_err()
        }),
        (r#"{"update":{"overrides":[],"x":1}}"#, |b| {
            decode::<ControlRequest>(b, Format::Json).is_err()
        }),
        (r#"{"code":"internal","message":"m","hint":"h"}"#, |b| {
            decode::<ErrorReply>(b, Format::Json).is_err()
        }),
        (r#"{"code":"no_such_code","message":"m"}"#, |b| {
            decode::<ErrorReply>(b, Format::Json).is_err()
        }),
    ];
    for (json, rejected) in cases {
        assert!(rejected(json.as_bytes()), "{json}");
    }
    // The same without the extra field is fine.
    assert!(decode::<StateMsg>(br#"{"seq":1,"t":0,"x":[],"q":0}"#, Format::Json).is_ok());
    assert!(decode::<ControlRequest>(br#"{"update":{"overrides":[]}}"#, Format::Json).is_ok());
    assert!(decode::<ControlRequest>(br#""close""#, Format::Json).is_ok());
    assert!(decode::<ControlRequest>(br#""open""#, Format::Json).is_err());
    assert!(decode::<ErrorReply>(br#"{"code":"internal","message":"m"}"#, Format::Json).is_ok());
    // JSON floats: only the three words are accepted as strings.
    assert!(decode::<StateMsg>(br#"{"seq":1,"t":"inf","x":["-inf","nan"],"q":0}"#, Format::Json).is_ok());
    for bad in ["\"Infinity\"", "\"NaN\"", "null", "\"1.0\"", "true"] {
        let json = format!(r#"{{"seq":1,"t":{bad},"x":[],"q":0}}"#);
        assert!(decode::<StateMsg>(json.as_bytes(), Format::Json).is_err(), "{json}");
    }
    // Integer fields do not take floats, negative numbers or overflow.
    for bad in ["1.5", "-1", "18446744073709551616"] {
        let json = format!(r#"{{"seq":{bad},"t":0,"x":[],"q":0}}"#);
        assert!(decode::<StateMsg>(json.as_bytes(), Format::Json).is_err(), "{json}");
    }
    assert!(decode::<StateMsg>(br#"{"seq":1,"t":0,"x":[],"q":65536}"#, Format::Json).is_err());
}

#[test]
fn oversized_input_is_rejected() {
    let big = vec![b' '; MAX_MESSAGE_BYTES + 1];
    let err = DecodeError::TooLarge {
        len: MAX_MESSAGE_BYTES + 1,
        max: MAX_MESSAGE_BYTES,
    };
    assert_eq!(decode::<StateMsg>(&big, Format::Json), Err(err.clone()));
    assert_eq!(decode::<StateMsg>(&big, Format::Bincode), Err(err.clone()));
    assert_eq!(err.error_code(), ErrorCode::PayloadTooLarge);
    // A state of exactly the limit decodes: 26 + 8 n = 65536 has no integer
    // solution, so pad a JSON one with whitespace.
    let mut ok = STATE_JSON.as_bytes().to_vec();
    ok.resize(MAX_MESSAGE_BYTES, b' ');
    assert_eq!(decode::<StateMsg>(&ok, Format::Json).unwrap(), golden_state());
    // The largest bincode state that fits: n = 8188 (65530 bytes).
    let s = StateMsg {
        seq: 1,
        t: 0.0,
        x: vec![1.0; 8188],
        q: 0,
    };
    let b = encode(&s, Format::Bincode);
    assert_eq!(b.len(), 65530);
    assert_eq!(decode::<StateMsg>(&b, Format::Bincode).unwrap(), s);
    let s = StateMsg {
        x: vec![1.0; 8189],
        ..s
    };
    let b = encode(&s, Format::Bincode);
    assert!(matches!(
        decode::<StateMsg>(&b, Format::Bincode),
        Err(DecodeError::TooLarge { .. })
    ));
}

#[test]
fn encodings_pick_the_decoder() {
    let bin = &STATE_BINCODE[..];
    let json = STATE_JSON.as_bytes();
    for enc in [
        "application/json",
        "application/json;utf-8",
        "text/json",
        "text/json;x",
        "Application/JSON",
    ] {
        assert_eq!(format_for_encoding(enc, bin), Ok(Format::Json), "{enc}");
    }
    assert_eq!(format_for_encoding(BINCODE_ENCODING, json), Ok(Format::Bincode));
    assert_eq!(
        format_for_encoding("application/x-sac-bincode;v3", bin),
        Ok(Format::Bincode)
    );
    assert_eq!(Format::Bincode.encoding(), BINCODE_ENCODING);
    assert_eq!(Format::Json.encoding(), JSON_ENCODING);
    assert_eq!(format!("{BINCODE_MIME};{BINCODE_SCHEMA}"), BINCODE_ENCODING);
    for enc in [
        "application/x-sac-bincode;v2",
        "application/x-sac-bincode;v1",
        "application/x-sac-bincode;v0",
        "application/x-sac-bincode",
    ] {
        let e = format_for_encoding(enc, bin).unwrap_err();
        assert!(matches!(e, DecodeError::UnsupportedVersion(_)), "{enc}: {e:?}");
        assert_eq!(e.error_code(), ErrorCode::UnsupportedVersion);
    }
    for enc in [
        "text/plain",
        "application/octet-stream",
        "zenoh/string",
        "application/cbor",
        "json",
    ] {
        let e = format_for_encoding(enc, json).unwrap_err();
        assert_eq!(e, DecodeError::UnsupportedEncoding(enc.to_owned()), "{enc}");
        assert_eq!(e.error_code(), ErrorCode::UnsupportedEncoding);
    }
}

#[test]
fn untyped_payloads_are_sniffed() {
    for enc in ["zenoh/bytes", "", "zenoh/bytes;anything"] {
        assert_eq!(
            format_for_encoding(enc, STATE_JSON.as_bytes()),
            Ok(Format::Json),
            "{enc}"
        );
        assert_eq!(format_for_encoding(enc, b" \n\t[1]"), Ok(Format::Json));
        assert_eq!(format_for_encoding(enc, b"\"close\""), Ok(Format::Json));
        assert_eq!(format_for_encoding(enc, &STATE_BINCODE), Ok(Format::Bincode));
        assert_eq!(format_for_encoding(enc, &ACTION_BINCODE), Ok(Format::Bincode));
        assert_eq!(format_for_encoding(enc, b""), Ok(Format::Bincode));
    }
    // A sniffed JSON state decodes.
    let f = format_for_encoding("zenoh/bytes", STATE_JSON.as_bytes()).unwrap();
    assert_eq!(decode::<StateMsg>(STATE_JSON.as_bytes(), f).unwrap(), golden_state());
}

#[test]
fn wrong_format_is_malformed() {
    assert!(matches!(
        decode::<StateMsg>(&STATE_BINCODE, Format::Json),
        Err(DecodeError::Malformed(_))
    ));
    assert!(decode::<StateMsg>(STATE_JSON.as_bytes(), Format::Bincode).is_err());
    // A bincode action is not a bincode state (lengths do not line up).
    assert!(decode::<StateMsg>(&ACTION_BINCODE, Format::Bincode).is_err());
    assert_eq!(DecodeError::Malformed(String::new()).error_code(), ErrorCode::Malformed);
}

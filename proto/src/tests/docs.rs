//! docs/protocol.md must agree with the code: its byte dumps are the golden
//! encodings, and every JSON example decodes strictly as its type.

use serde::de::DeserializeOwned;

use super::golden::{ACTION_BINCODE, ACTION_JSON, STATE_BINCODE, STATE_JSON, TERMINAL_JSON};
use super::*;

const DOC: &str = include_str!("../../../docs/protocol.md");

/// The bodies of the fenced code blocks that directly follow each
/// `<!-- {kind}:{name} -->` marker, with their names.
fn blocks(kind: &str) -> Vec<(&'static str, &'static str)> {
    let open = format!("<!-- {kind}:");
    let mut out = Vec::new();
    let mut rest = DOC;
    while let Some(i) = rest.find(&open) {
        rest = &rest[i + open.len()..];
        let end = rest.find(" -->").expect("unterminated marker");
        let name = &rest[..end];
        rest = &rest[end..];
        let fence = rest.find("```").expect("marker without a code block");
        // Only blank space between the marker and its block.
        assert!(
            rest[" -->".len()..fence].trim().is_empty(),
            "{kind}:{name}: text before the block"
        );
        let body_start = fence + rest[fence..].find('\n').expect("fence line") + 1;
        let body_len = rest[body_start..].find("```").expect("unterminated block");
        out.push((name, &rest[body_start..body_start + body_len]));
        rest = &rest[body_start + body_len + 3..];
    }
    out
}

/// The bytes of a dump: `# comments` and `+offset` tokens dropped, the rest
/// hex (any grouping).
fn parse_hex(body: &str) -> Vec<u8> {
    let mut digits = String::new();
    for line in body.lines() {
        let line = line.split('#').next().unwrap();
        for tok in line.split_whitespace().filter(|t| !t.starts_with('+')) {
            assert!(tok.chars().all(|c| c.is_ascii_hexdigit()), "not hex: {tok:?}");
            digits.push_str(tok);
        }
    }
    assert!(digits.len().is_multiple_of(2), "odd number of hex digits");
    (0..digits.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&digits[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn byte_dumps_are_the_golden_encodings() {
    let dumps = blocks("golden");
    let mut seen = 0;
    for (name, body) in &dumps {
        let expected: Option<&[u8]> = match *name {
            "state-bincode" | "state-hex" | "state-bytes" => Some(&STATE_BINCODE),
            "action-bincode" | "action-hex" | "action-bytes" => Some(&ACTION_BINCODE),
            _ => None,
        };
        if let Some(expected) = expected {
            assert_eq!(parse_hex(body), expected, "docs/protocol.md golden:{name}");
            seen += 1;
        }
    }
    assert_eq!(seen, 6, "expected six byte dumps in docs/protocol.md");
    // The batch of 5.13: the golden state for session s1, tagged with the
    // key of 4.6 for s1's state key.
    let batch = dumps
        .iter()
        .find(|(n, _)| *n == "batch-bincode")
        .expect("golden:batch-bincode");
    let key = auth::SessionKey::from_hex("000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f").unwrap();
    let tag = key.signer(&keys::state("sac", "s1")).tag(&STATE_BINCODE);
    let mut w = batch::BatchWriter::new();
    w.push("s1", &tag, &STATE_BINCODE);
    assert_eq!(
        parse_hex(batch.1),
        w.as_bytes(),
        "docs/protocol.md golden:batch-bincode"
    );
    // The dumps are the encodings of the documented messages.
    assert_eq!(encode(&golden_state(), Format::Bincode), STATE_BINCODE);
    assert_eq!(encode(&golden_action(), Format::Bincode), ACTION_BINCODE);
}

#[test]
fn json_dumps_are_the_golden_encodings() {
    let mut seen = 0;
    for (name, body) in blocks("golden") {
        let expected = match name {
            "state-json" => STATE_JSON,
            "action-json" => ACTION_JSON,
            "terminal-json" => TERMINAL_JSON,
            _ => continue,
        };
        assert_eq!(body.trim(), expected, "docs/protocol.md golden:{name}");
        seen += 1;
    }
    assert_eq!(seen, 3);
}

#[test]
fn the_auth_tag_example_is_what_the_code_computes() {
    let body = blocks("golden")
        .into_iter()
        .find(|(n, _)| *n == "auth-tag")
        .expect("docs/protocol.md golden:auth-tag")
        .1;
    let key: Vec<u8> = (0u8..32).collect();
    let key = auth::SessionKey::new(key.as_slice().try_into().unwrap());
    let tag = key.signer("sac/ses/a/state").tag(b"payload");
    assert_eq!(body.trim(), auth::to_hex(&tag), "docs/protocol.md golden:auth-tag");
}

fn check<T: DeserializeOwned + serde::Serialize>(name: &str, body: &str) {
    let v: T = decode(body.as_bytes(), Format::Json)
        .unwrap_or_else(|e| panic!("docs/protocol.md example:{name} does not decode: {e}\n{body}"));
    // And the decoded value survives a round trip.
    let again: T = decode(&encode(&v, Format::Json), Format::Json).unwrap();
    assert_eq!(encode(&again, Format::Bincode), encode(&v, Format::Bincode), "{name}");
}

#[test]
fn json_examples_decode_strictly() {
    let examples = blocks("example");
    assert!(examples.len() >= 12, "found {}", examples.len());
    for (name, body) in examples {
        match name {
            "Param" => check::<Param>(name, body),
            "Value" => check::<Value>(name, body),
            "CreateRequest" => check::<CreateRequest>(name, body),
            "SessionInfo" => check::<SessionInfo>(name, body),
            "ControlRequest" => check::<ControlRequest>(name, body),
            "ControlReply" => check::<ControlReply>(name, body),
            "ErrorReply" => check::<ErrorReply>(name, body),
            "SessionList" => check::<SessionList>(name, body),
            "SessionStatus" => check::<SessionStatus>(name, body),
            "ServerStatus" => check::<ServerStatus>(name, body),
            "ModelList" => check::<ModelList>(name, body),
            "ModelRequest" => check::<ModelRequest>(name, body),
            other => panic!("docs/protocol.md: unknown example type {other}"),
        }
    }
}

#[test]
fn doc_examples_say_what_the_code_does() {
    // The walk-through's session keys are the ones SessionKeys builds.
    let info: SessionInfo = decode(
        blocks("example")
            .iter()
            .find(|(n, _)| *n == "SessionInfo")
            .unwrap()
            .1
            .as_bytes(),
        Format::Json,
    )
    .unwrap();
    assert_eq!(info.keys, SessionKeys::new("sac", &info.session));
    assert_eq!(info.version, PROTOCOL_VERSION);
    // The documented encoding strings and limits.
    for s in [BINCODE_ENCODING, JSON_ENCODING, "65536"] {
        assert!(DOC.contains(s), "{s}");
    }
    assert_eq!(MAX_MESSAGE_BYTES, 65536);
    // Every error code appears in the table with its number.
    for c in ErrorCode::ALL {
        let row = format!("| {} | `{}` |", c.code(), c.name());
        assert!(DOC.contains(&row), "missing error row {row}");
    }
}

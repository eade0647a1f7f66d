//! Parameter values ([`Value`], [`Param`]) and the JSON convention for
//! non-finite floats that every message of this crate follows.
//!
//! # Non-finite floats in JSON
//!
//! JSON has no literal for infinities or NaN, and `serde_json` would silently
//! write them as `null`. Every `f64` of every message (single fields, lists,
//! [`Value::Num`], [`Value::List`]) is therefore written in JSON as
//!
//! - a JSON number when it is finite (shortest representation that reads back
//!   to the same bits, so finite values round-trip exactly, `-0.0` included);
//! - the string `"inf"`, `"-inf"` or `"nan"` otherwise.
//!
//! Readers accept a JSON number (integer or not) or exactly one of those three
//! strings. NaN payload and sign bits are not preserved in JSON (`"nan"` reads
//! back as the canonical quiet NaN); bincode keeps all 64 bits.

use std::fmt;

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::ser::Serializer;
use serde::{Deserialize, Serialize};

/// The JSON spelling of `+∞`.
pub const JSON_INF: &str = "inf";
/// The JSON spelling of `−∞`.
pub const JSON_NEG_INF: &str = "-inf";
/// The JSON spelling of NaN.
pub const JSON_NAN: &str = "nan";

/// Maps a non-finite float to its JSON string, `None` for finite ones.
fn non_finite_name(x: f64) -> Option<&'static str> {
    if x.is_nan() {
        Some(JSON_NAN)
    } else if x == f64::INFINITY {
        Some(JSON_INF)
    } else if x == f64::NEG_INFINITY {
        Some(JSON_NEG_INF)
    } else {
        None
    }
}

/// Maps one of the three JSON spellings back to its float.
fn non_finite_from_name(s: &str) -> Option<f64> {
    match s {
        JSON_INF => Some(f64::INFINITY),
        JSON_NEG_INF => Some(f64::NEG_INFINITY),
        JSON_NAN => Some(f64::NAN),
        _ => None,
    }
}

/// One `f64` in the convention above: a newtype so lists can reuse it.
#[derive(Clone, Copy, Debug)]
struct Flex(f64);

impl Serialize for Flex {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable()
            && let Some(name) = non_finite_name(self.0)
        {
            return s.serialize_str(name);
        }
        s.serialize_f64(self.0)
    }
}

/// Visitor for one JSON float (number or one of the three strings).
struct FlexVisitor;

impl Visitor<'_> for FlexVisitor {
    type Value = f64;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a number or one of \"inf\", \"-inf\", \"nan\"")
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
        Ok(v)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
        Ok(v as f64)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
        Ok(v as f64)
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
        non_finite_from_name(v).ok_or_else(|| E::invalid_value(de::Unexpected::Str(v), &self))
    }
}

impl<'de> Deserialize<'de> for Flex {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        if d.is_human_readable() {
            d.deserialize_any(FlexVisitor).map(Flex)
        } else {
            f64::deserialize(d).map(Flex)
        }
    }
}

/// `#[serde(with = "sac_proto::value::flex_f64")]` for one `f64` field: a JSON
/// number, or `"nan"`, `"inf"`, `"-inf"` (bincode: the plain `f64`).
pub mod flex_f64 {
    use super::Flex;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// Writes one float.
    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        Flex(*x).serialize(s)
    }

    /// Reads one float.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Flex::deserialize(d).map(|f| f.0)
    }
}

/// `#[serde(with = "sac_proto::value::flex_vec")]` for one `Vec<f64>` field,
/// each entry as [`flex_f64`].
pub mod flex_vec {
    use super::{Flex, FlexSeqVisitor};
    use serde::{Deserializer, Serializer};

    /// Writes a list of floats.
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| Flex(*x)))
    }

    /// Reads a list of floats.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        d.deserialize_seq(FlexSeqVisitor)
    }
}

/// Visitor for a list of floats, reading each element as a [`Flex`].
struct FlexSeqVisitor;

impl<'de> Visitor<'de> for FlexSeqVisitor {
    type Value = Vec<f64>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a list of numbers")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
        // The hint comes from the (untrusted) length prefix: cap it by what a
        // message of the maximum size could hold.
        let cap = seq.size_hint().unwrap_or(0).min(crate::codec::MAX_MESSAGE_BYTES / 8);
        let mut out = Vec::with_capacity(cap);
        while let Some(Flex(x)) = seq.next_element()? {
            out.push(x);
        }
        Ok(out)
    }
}

/// The value of one parameter field.
///
/// Which variant a field takes is defined by the model and by the SAC
/// settings (`sac.horizon` is a number, `cost.q` a list, `sac.saturation` a
/// text, `terminal` a bool); a server answers a wrong kind with
/// `invalid_params`.
///
/// # Encodings
///
/// - JSON (untagged): a number, an array of numbers, a string or a bool.
///   Non-finite floats follow the [module convention](self): `"inf"`, `"-inf"`,
///   `"nan"`, inside lists too. Consequently a [`Value::Text`] that is exactly
///   `"inf"`, `"-inf"` or `"nan"` is read back as [`Value::Num`]; no text
///   parameter takes those words. An empty JSON array is an empty
///   [`Value::List`].
/// - bincode: serde's externally tagged enum, a `u32` variant index (`Num` = 0,
///   `List` = 1, `Text` = 2, `Bool` = 3) followed by the variant's data.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A scalar (seconds, weights, gains … in the unit the field documents).
    Num(f64),
    /// A vector or a row-major matrix (e.g. `cost.q` with n or n·n entries).
    List(Vec<f64>),
    /// A choice among named options (e.g. `sac.saturation = "box-qp"`).
    Text(String),
    /// A switch (e.g. `terminal = true`).
    Bool(bool),
}

impl Value {
    /// The kind's name as used in error messages: "number", "list", "text", "bool".
    pub fn kind(&self) -> &'static str {
        match self {
            Value::Num(_) => "number",
            Value::List(_) => "list",
            Value::Text(_) => "text",
            Value::Bool(_) => "bool",
        }
    }
}

impl From<f64> for Value {
    fn from(x: f64) -> Self {
        Value::Num(x)
    }
}

impl From<Vec<f64>> for Value {
    fn from(v: Vec<f64>) -> Self {
        Value::List(v)
    }
}

impl From<&[f64]> for Value {
    fn from(v: &[f64]) -> Self {
        Value::List(v.to_vec())
    }
}

impl From<String> for Value {
    fn from(s: String) -> Self {
        Value::Text(s)
    }
}

impl From<&str> for Value {
    fn from(s: &str) -> Self {
        Value::Text(s.to_owned())
    }
}

impl From<bool> for Value {
    fn from(b: bool) -> Self {
        Value::Bool(b)
    }
}

/// The binary (externally tagged) mirror of [`Value`] used for decoding.
#[derive(Deserialize)]
#[serde(rename = "Value")]
enum BinValue {
    Num(f64),
    List(Vec<f64>),
    Text(String),
    Bool(bool),
}

impl Serialize for Value {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            match self {
                Value::Num(x) => Flex(*x).serialize(s),
                Value::List(v) => flex_vec::serialize(v, s),
                Value::Text(t) => s.serialize_str(t),
                Value::Bool(b) => s.serialize_bool(*b),
            }
        } else {
            match self {
                Value::Num(x) => s.serialize_newtype_variant("Value", 0, "Num", x),
                Value::List(v) => s.serialize_newtype_variant("Value", 1, "List", v),
                Value::Text(t) => s.serialize_newtype_variant("Value", 2, "Text", t),
                Value::Bool(b) => s.serialize_newtype_variant("Value", 3, "Bool", b),
            }
        }
    }
}

/// Visitor for the untagged JSON form of [`Value`].
struct JsonValueVisitor;

impl<'de> Visitor<'de> for JsonValueVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a number, a list of numbers, a string or a bool")
    }

    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        Ok(Value::Num(v))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Value, E> {
        Ok(Value::Num(v as f64))
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Value, E> {
        Ok(Value::Num(v as f64))
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<Value, E> {
        Ok(match non_finite_from_name(v) {
            Some(x) => Value::Num(x),
            None => Value::Text(v.to_owned()),
        })
    }

    fn visit_string<E: de::Error>(self, v: String) -> Result<Value, E> {
        Ok(match non_finite_from_name(&v) {
            Some(x) => Value::Num(x),
            None => Value::Text(v),
        })
    }

    fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Value, A::Error> {
        FlexSeqVisitor.visit_seq(seq).map(Value::List)
    }
}

impl<'de> Deserialize<'de> for Value {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        if d.is_human_readable() {
            d.deserialize_any(JsonValueVisitor)
        } else {
            Ok(match BinValue::deserialize(d)? {
                BinValue::Num(x) => Value::Num(x),
                BinValue::List(v) => Value::List(v),
                BinValue::Text(t) => Value::Text(t),
                BinValue::Bool(b) => Value::Bool(b),
            })
        }
    }
}

/// One parameter: an override sent by a client, or one field of a session's
/// resolved parameter set reported by the server.
///
/// JSON: `{"key": "sac.horizon", "value": 1.5}`. bincode: `key` (String) then
/// `value` ([`Value`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Param {
    /// Dotted field name: `sac.*` (controller settings, e.g. "sac.horizon"),
    /// `cost.*` ("cost.q"), `params.*` (model constants, "params.h"),
    /// `bounds.*` ("bounds.max"), `terminal.*`, `reference*`, `goal`. The
    /// catalogue of a model is in its [`ModelInfo`](crate::ModelInfo) and in
    /// the resolved list of [`SessionInfo::params`](crate::SessionInfo::params).
    pub key: String,
    /// The field's value, in the unit the field documents.
    pub value: Value,
}

impl Param {
    /// A parameter from a key and anything convertible to a [`Value`].
    pub fn new(key: impl Into<String>, value: impl Into<Value>) -> Self {
        Param {
            key: key.into(),
            value: value.into(),
        }
    }

    /// A parameter from a command line's `KEY=VALUE`: `true`/`false` is a
    /// bool, a number a number, `[a, b, …]` a list of numbers (every entry
    /// must be one), anything else text.
    ///
    /// ```
    /// use sac_proto::{Param, Value};
    /// assert_eq!(Param::parse_assignment("cost.r=[0.5, 2]").unwrap().value, Value::List(vec![0.5, 2.0]));
    /// assert_eq!(Param::parse_assignment("sac.horizon=1.5").unwrap().value, Value::Num(1.5));
    /// assert!(Param::parse_assignment("cost.r=[0.5, x]").is_err());
    /// assert!(Param::parse_assignment("cost.r").is_err());
    /// ```
    pub fn parse_assignment(s: &str) -> Result<Param, String> {
        let (k, v) = s
            .split_once('=')
            .ok_or_else(|| format!("expected KEY=VALUE, got {s:?}"))?;
        let (k, v) = (k.trim(), v.trim());
        if k.is_empty() {
            return Err(format!("expected KEY=VALUE, got {s:?}: the key is empty"));
        }
        let value = match v {
            "true" | "false" => Value::Bool(v == "true"),
            _ => match (v.parse::<f64>(), v.strip_prefix('[').and_then(|i| i.strip_suffix(']'))) {
                (Ok(x), _) => Value::Num(x),
                (Err(_), Some(inner)) => Value::List(
                    inner
                        .split(',')
                        .map(str::trim)
                        .filter(|e| !e.is_empty())
                        .map(|e| {
                            e.parse::<f64>()
                                .map_err(|_| format!("{k}: {e:?} in {v} is not a number"))
                        })
                        .collect::<Result<_, _>>()?,
                ),
                (Err(_), None) => Value::Text(v.to_string()),
            },
        };
        Ok(Param {
            key: k.to_string(),
            value,
        })
    }
}

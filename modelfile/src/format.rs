//! The model file's document: what JSON5 deserializes into, before any
//! expression is read. `docs/models.md` specifies every field.

use std::fmt;
use std::marker::PhantomData;

use serde::Deserialize;
use serde::de::{self, Deserializer, MapAccess, Visitor};

/// A JSON5 object read in file order, refusing a key given twice (serde's
/// maps keep the last one silently; a definition written twice is a mistake).
#[derive(Clone, Debug, PartialEq)]
pub struct Ordered<T>(pub Vec<(String, T)>);

impl<T> Default for Ordered<T> {
    fn default() -> Self {
        Ordered(Vec::new())
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Ordered<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Ordered<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut out: Vec<(String, T)> = Vec::new();
                while let Some(k) = map.next_key::<String>()? {
                    if out.iter().any(|(n, _)| *n == k) {
                        return Err(de::Error::custom(format!("duplicate key {k:?}")));
                    }
                    let v = map.next_value()?;
                    out.push((k, v));
                }
                Ok(Ordered(out))
            }
        }
        d.deserialize_map(V(PhantomData))
    }
}

/// An expression: text, or a bare number for convenience.
#[derive(Clone, Debug, PartialEq)]
pub struct Expr(pub String);

impl<'de> Deserialize<'de> for Expr {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Expr;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an expression (a string or a number)")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<Expr, E> {
                Ok(Expr(s.to_string()))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Expr, E> {
                Ok(Expr(format!("{v:?}")))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Expr, E> {
                Ok(Expr(v.to_string()))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Expr, E> {
                Ok(Expr(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

/// A whole model file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Document {
    /// Registry name.
    pub name: String,
    /// One line (or a paragraph) on what it is and its conventions.
    #[serde(default)]
    pub description: String,
    /// The state components, in order.
    pub states: Vec<StateDoc>,
    /// The control components, in order.
    pub controls: Vec<ControlDoc>,
    /// Physical parameters.
    #[serde(default)]
    pub params: Vec<ParamDoc>,
    /// Named functions of their arguments, inlined where called.
    #[serde(default)]
    pub functions: Ordered<FunctionDoc>,
    /// Named intermediate definitions shared by every expression.
    #[serde(default)]
    pub defs: Ordered<Expr>,
    /// The dynamics of a smooth model (exactly one of this and `locations`).
    #[serde(default)]
    pub dynamics: Option<DynamicsDoc>,
    /// The locations of a hybrid model.
    #[serde(default)]
    pub locations: Vec<LocationDoc>,
    /// Extra running costs a preset may name (`cost.penalty`).
    #[serde(default)]
    pub penalties: Ordered<PenaltyDoc>,
    /// Reference paths a preset may name (`reference`).
    #[serde(default)]
    pub paths: Ordered<PathDoc>,
    /// Presets; the first is the default.
    pub presets: Vec<PresetDoc>,
}

/// One state component.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateDoc {
    /// Name (an identifier).
    pub name: String,
    /// Unit, for people.
    #[serde(default)]
    pub unit: String,
    /// Whether tracking errors on it wrap to [−π, π].
    #[serde(default)]
    pub angle: bool,
}

/// One control component.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlDoc {
    /// Name (an identifier).
    pub name: String,
    /// Unit, for people.
    #[serde(default)]
    pub unit: String,
    /// Lower bound (the presets' default).
    pub min: f64,
    /// Upper bound (the presets' default).
    pub max: f64,
}

/// One physical parameter.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamDoc {
    /// Name (an identifier; the preset field is `params.<name>`).
    pub name: String,
    /// Unit, for people.
    #[serde(default)]
    pub unit: String,
    /// Default value.
    pub default: f64,
    /// What it is.
    #[serde(default)]
    pub description: String,
}

/// A named function.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FunctionDoc {
    /// Argument names.
    pub args: Vec<String>,
    /// Body; sees its arguments, parameters, constants and other functions.
    pub expr: Expr,
}

/// Control-affine dynamics: `f` (checked affine in u) or `g` and `h`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicsDoc {
    /// ẋ = f(t, x, u), n expressions.
    #[serde(default)]
    pub f: Option<Vec<Expr>>,
    /// Drift g(t, x), n expressions.
    #[serde(default)]
    pub g: Option<Vec<Expr>>,
    /// Input matrix h(t, x): n rows of m expressions.
    #[serde(default)]
    pub h: Option<Vec<Vec<Expr>>>,
}

/// One location of a hybrid model.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocationDoc {
    /// Name (a preset's `q0` may use it).
    pub name: String,
    /// Definitions seen only in this location.
    #[serde(default)]
    pub defs: Ordered<Expr>,
    /// The flow in this location.
    pub dynamics: DynamicsDoc,
    /// The guards leaving it.
    #[serde(default)]
    pub guards: Vec<GuardDoc>,
}

/// A guard Φ with its reset Ω.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuardDoc {
    /// Name, for people and errors.
    #[serde(default)]
    pub name: String,
    /// Φ(t, x): fires when it goes from positive to zero or below.
    pub guard: Expr,
    /// The location it leads to (unless a branch says otherwise).
    pub to: String,
    /// Ω(t, x): the state just after (n expressions); identity when absent.
    #[serde(default)]
    pub reset: Option<Vec<Expr>>,
    /// Alternative targets, tried in order on the state before the reset:
    /// the first whose `when` is positive wins.
    #[serde(default)]
    pub branches: Vec<BranchDoc>,
}

/// An alternative target of a guard.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BranchDoc {
    /// Taken when this is positive.
    pub when: Expr,
    /// The location then.
    pub to: String,
}

/// A named extra running cost p(x) ≥ 0.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PenaltyDoc {
    /// Names of its numeric parameters (the preset's `cost.penalty_params`).
    #[serde(default)]
    pub params: Vec<String>,
    /// p(x).
    pub expr: Expr,
    /// What it is.
    #[serde(default)]
    pub description: String,
}

/// How a path's goal depends on the state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PathKind {
    /// x_d(t).
    Time,
    /// x_d(t, x), re-evaluated along the prediction with its Jacobian.
    State,
    /// x_d(t₀, x₀) at the sampling instant, held over the horizon.
    Held,
}

/// A named reference path.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathDoc {
    /// Names of its numeric parameters (the preset's `reference.params`).
    #[serde(default)]
    pub params: Vec<String>,
    /// How it depends on the state.
    pub kind: PathKind,
    /// x_d: n expressions.
    pub x: Vec<Expr>,
    /// What it is.
    #[serde(default)]
    pub description: String,
}

/// A preset's field value: the flat view's kinds, or a table of fields.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum FieldValue {
    /// A switch.
    Bool(bool),
    /// A number.
    Num(f64),
    /// A name.
    Text(String),
    /// A list of numbers.
    List(Vec<f64>),
    /// Nested fields: `{sac: {horizon: 1}}` is `"sac.horizon": 1`.
    Table(Ordered<FieldValue>),
}

/// A preset.
#[derive(Clone, Debug, Deserialize)]
pub struct PresetDoc {
    /// Name within the model.
    pub name: String,
    /// What it is for.
    #[serde(default)]
    pub description: String,
    /// An earlier preset of this file to start from (else the file's defaults).
    #[serde(default)]
    pub base: Option<String>,
    /// The fields, in order, with the names a create request's overrides (and `sac-plant --set`) take.
    #[serde(flatten)]
    pub fields: Ordered<FieldValue>,
}

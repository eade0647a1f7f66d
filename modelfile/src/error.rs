//! Everything that can be wrong with a model file, each kind its own variant
//! with a stable code for the wire (`docs/models.md` lists them).

use std::fmt;

use sac_models::PresetError;

/// A position in the model file: 1-based line and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pos {
    /// Line, from 1.
    pub line: usize,
    /// Column (in characters), from 1.
    pub column: usize,
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)
    }
}

/// Where an error is: the field path (`locations[1].guards[0].reset[2]`) and,
/// when it can be found in the text, the line and column.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct At {
    /// The field path.
    pub path: String,
    /// The position in the file.
    pub pos: Option<Pos>,
}

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.pos {
            Some(p) => write!(f, "{p} ({})", self.path),
            None => f.write_str(&self.path),
        }
    }
}

/// Why a model file was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The text is not JSON5, or an expression does not parse.
    #[error("syntax error at {at}: {message}")]
    Syntax {
        /// Where.
        at: At,
        /// What.
        message: String,
    },
    /// A field is missing, unknown or of the wrong kind.
    #[error("{at}: {message}")]
    Schema {
        /// Where.
        at: At,
        /// What.
        message: String,
    },
    /// An expression names something that does not exist.
    #[error("{at}: unknown name {name:?}{}", nearest.as_ref().map(|n| format!("; did you mean {n:?}?")).unwrap_or_default())]
    UnknownSymbol {
        /// Where.
        at: At,
        /// The name.
        name: String,
        /// The closest known name.
        nearest: Option<String>,
    },
    /// A list has the wrong length (dynamics rows, h columns, a reset, a call's arguments).
    #[error("{at}: expected {expected}, got {got}")]
    Count {
        /// Where.
        at: At,
        /// What was needed.
        expected: String,
        /// What was given.
        got: usize,
    },
    /// Something is named twice (a state, a definition, a location, ...).
    #[error("{at}: {name:?} is defined more than once")]
    Duplicate {
        /// Where.
        at: At,
        /// The name.
        name: String,
    },
    /// Definitions or functions refer to each other in a circle.
    #[error("{at}: definitions refer to each other in a circle: {}", cycle.join(" -> "))]
    Cycle {
        /// Where.
        at: At,
        /// The names around the circle, back to the first.
        cycle: Vec<String>,
    },
    /// ẋ is not affine in u (SAC needs ẋ = g(x) + h(x) u), or a control
    /// appears where only the state may (guards, resets, g, h, penalties).
    #[error("{at}: {message}")]
    NotAffine {
        /// Where.
        at: At,
        /// What, naming the state row and control.
        message: String,
    },
    /// Over a size limit (file bytes, states, expression size, derived graph).
    #[error("{at}: too large: {message}")]
    TooLarge {
        /// Where.
        at: At,
        /// Which limit.
        message: String,
    },
    /// A value is not allowed (a bound, a default, a name that is not an identifier).
    #[error("{at}: {message}")]
    Invalid {
        /// Where.
        at: At,
        /// What.
        message: String,
    },
    /// A preset does not build (a field, a dimension, the controller's validation).
    #[error("preset {preset:?}: {error}")]
    Preset {
        /// The preset.
        preset: String,
        /// Why.
        error: PresetError,
    },
}

impl ModelError {
    /// The stable name of the error kind (the wire sends it with `bad_model`).
    pub fn code(&self) -> &'static str {
        match self {
            ModelError::Syntax { .. } => "syntax",
            ModelError::Schema { .. } => "schema",
            ModelError::UnknownSymbol { .. } => "unknown_symbol",
            ModelError::Count { .. } => "count",
            ModelError::Duplicate { .. } => "duplicate",
            ModelError::Cycle { .. } => "cycle",
            ModelError::NotAffine { .. } => "not_affine",
            ModelError::TooLarge { .. } => "too_large",
            ModelError::Invalid { .. } => "invalid",
            ModelError::Preset { .. } => "preset",
        }
    }

    /// Where the error is, when it is about one place.
    pub fn at(&self) -> Option<&At> {
        match self {
            ModelError::Syntax { at, .. }
            | ModelError::Schema { at, .. }
            | ModelError::UnknownSymbol { at, .. }
            | ModelError::Count { at, .. }
            | ModelError::Duplicate { at, .. }
            | ModelError::Cycle { at, .. }
            | ModelError::NotAffine { at, .. }
            | ModelError::TooLarge { at, .. }
            | ModelError::Invalid { at, .. } => Some(at),
            ModelError::Preset { .. } => None,
        }
    }
}

/// The nearest of `known` to `name` by edit distance, if any is close.
pub fn nearest<'a>(name: &str, known: impl Iterator<Item = &'a str>) -> Option<String> {
    let mut best: Option<(usize, &str)> = None;
    for k in known {
        let d = levenshtein(name, k);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, k));
        }
    }
    best.filter(|(d, k)| *d <= 2.max(name.len().min(k.len()) / 3))
        .map(|(_, k)| k.to_string())
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    #[test]
    fn nearest_names() {
        let known = ["theta", "theta_dot", "x", "omega", "sin"];
        assert_eq!(
            super::nearest("thetta", known.iter().copied()).as_deref(),
            Some("theta")
        );
        assert_eq!(super::nearest("omgea", known.iter().copied()).as_deref(), Some("omega"));
        assert_eq!(super::nearest("zzzzzzzz", known.iter().copied()), None);
    }
}

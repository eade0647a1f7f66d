//! # sac-modelfile: plants of the user's own
//!
//! A model file (JSON5, specified in `docs/models.md`) describes a
//! control-affine plant the way a textbook does: states, controls,
//! parameters, named definitions, ẋ = g(x) + h(x)u (or f(x, u), checked
//! affine), and for hybrid plants locations, guards and resets, plus presets.
//! This crate turns the text into a registry entry that behaves exactly like
//! a compiled-in model:
//!
//! 1. [`format`]: the document (serde, JSON5).
//! 2. [`expr`]: each expression parsed, with spans for errors.
//! 3. [`compile`]: names resolved, definitions ordered, functions inlined,
//!    affinity checked, D_x f, D_x Φ, D_x Ω and gradients derived
//!    symbolically in one hash-consed [`graph`].
//! 4. [`model`]: per preset, the graph specialized to the parameter values and
//!    flattened into register [`tape`]s behind `sac_core::Model`.
//!
//! ```
//! let text = r#"{
//!   name: "pendulum",
//!   states: [{name: "theta", unit: "rad", angle: true}, {name: "omega", unit: "rad/s"}],
//!   controls: [{name: "tau", unit: "N m", min: -2, max: 2}],
//!   params: [{name: "g", default: 9.81}, {name: "l", default: 1}],
//!   dynamics: { f: ["omega", "g / l * sin(theta) + tau"] },
//!   presets: [{name: "up", sac: {horizon: 1.0}, x0: [3.0, 0.0]}],
//! }"#;
//! let entry = sac_modelfile::load(text, sac_models::Origin::Inline).unwrap();
//! let preset = entry.default_preset();
//! let mut sac = entry.controller(&preset).unwrap();
//! let mut out = sac_core::DynOutcome::default();
//! sac.step(0.0, &preset.x0, 0, &mut out).unwrap();
//! assert!(out.j_init > 0.0);
//! ```

#![deny(missing_docs)]

pub mod check;
pub mod compile;
pub mod error;
pub mod eval;
pub mod expr;
pub mod format;
pub mod graph;
#[cfg(feature = "jit")]
pub mod jit;
pub mod model;
pub mod show;
pub mod tape;

use std::sync::Arc;

use sac_models::{ModelEntry, Origin};

pub use compile::{Program, compile};
pub use error::ModelError;

/// Compiles a model file and builds its registry entry (every preset checked).
pub fn load(text: &str, origin: Origin) -> Result<ModelEntry, ModelError> {
    let program = Arc::new(compile(text)?);
    model::entry(program, origin)
}

/// [`load`] with a chosen evaluation backend (the tape, or native code with
/// feature `jit`; [`eval::Backend::default_for_build`] is what `load` uses).
pub fn load_with(text: &str, origin: Origin, backend: eval::Backend) -> Result<ModelEntry, ModelError> {
    let program = Arc::new(compile(text)?);
    model::entry_with(program, origin, backend)
}

/// The built-in models re-expressed as model files (what `sac model show`
/// prints for them, and what the tests check against the compiled code).
pub const BUILTIN_FILES: &[(&str, &str)] = &[
    ("cart-pendulum", include_str!("../../models/files/cart-pendulum.json5")),
    (
        "cart-pendulum-reduced",
        include_str!("../../models/files/cart-pendulum-reduced.json5"),
    ),
    ("pendubot", include_str!("../../models/files/pendubot.json5")),
    ("acrobot", include_str!("../../models/files/acrobot.json5")),
    ("diff-drive", include_str!("../../models/files/diff-drive.json5")),
    ("bouncing-mass", include_str!("../../models/files/bouncing-mass.json5")),
    ("bouncing-ball", include_str!("../../models/files/bouncing-ball.json5")),
    ("walker", include_str!("../../models/files/walker.json5")),
    ("slip", include_str!("../../models/files/slip.json5")),
];

//! Errors. Following OpEn's split, a parameter problem is a [`ConfigError`] found
//! when a controller is built, a bad input or a numerical blow-up during a step is
//! a [`SacError`], and "no improving action this step" is neither: it is a
//! [`crate::StepStatus`] inside `Ok`.

use crate::config::Saturation;
use crate::model::Location;

/// A parameter that no controller can be built with.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A field is NaN or infinite.
    #[error("{field} must be finite")]
    NotFinite {
        /// The field.
        field: &'static str,
    },
    /// A field that must be positive is not.
    #[error("{field} must be positive, got {value}")]
    NotPositive {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A field is outside its range.
    #[error("{field} = {value} is out of range: expected {expected}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
    /// R is not symmetric.
    #[error("R must be symmetric")]
    RNotSymmetric,
    /// R is not positive definite.
    #[error("R must be positive definite")]
    RNotPositiveDefinite,
    /// Q or P1 is not symmetric positive semi-definite.
    #[error("{field} must be symmetric positive semi-definite")]
    WeightNotPsd {
        /// `"Q"` or `"P1"`.
        field: &'static str,
    },
    /// u_min > u_max for a component.
    #[error("bounds of control {index} are inverted: min {min} > max {max}")]
    BoundsInverted {
        /// The control component.
        index: usize,
        /// Its lower bound.
        min: f64,
        /// Its upper bound.
        max: f64,
    },
    /// The saturation method's precondition on the bounds fails (Props. 1–3).
    #[error(
        "bounds of control {index} ([{min}, {max}]) must contain 0 for {method:?} saturation{}",
        if matches!(method, Saturation::VectorScaling) { " strictly (u_min < 0 < u_max, Prop. 2)" } else { "" }
    )]
    BoundsDoNotStraddleZero {
        /// The control component.
        index: usize,
        /// Its lower bound.
        min: f64,
        /// Its upper bound.
        max: f64,
        /// The method that needs it.
        method: Saturation,
    },
    /// Element-wise saturation needs R = cI (Prop. 3).
    #[error("element-wise saturation needs R = c·I (Prop. 3); use box-qp for a general R")]
    ElementwiseNeedsScalarR,
    /// A barrier term names a state component that does not exist, or has a bad shape.
    #[error("barrier {index} is invalid: {reason}")]
    BadBarrier {
        /// Which barrier.
        index: usize,
        /// Why.
        reason: &'static str,
    },
    /// A sampled reference does not have strictly increasing times, or is empty.
    #[error("reference samples must be non-empty with strictly increasing times")]
    BadReference,
    /// A vector or matrix has the wrong size (only at the type-erased boundary).
    #[error("{field} has {got} entries, expected {expected}")]
    Dimension {
        /// The field.
        field: &'static str,
        /// The size the model needs.
        expected: usize,
        /// The size given.
        got: usize,
    },
}

/// A step that cannot produce an outcome.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SacError {
    /// The measured state has a NaN or infinite component.
    #[error("state component {index} is not finite")]
    NonFiniteState {
        /// The component.
        index: usize,
    },
    /// The state's time is NaN or infinite.
    #[error("state time is not finite")]
    NonFiniteTime,
    /// The state has the wrong number of components (type-erased boundary only).
    #[error("state has {got} components, model needs {expected}")]
    StateDimension {
        /// The model's state dimension.
        expected: usize,
        /// What was given.
        got: usize,
    },
    /// A location the model does not have.
    #[error("location {0} does not exist in this model")]
    UnknownLocation(Location),
    /// The plant time is so large that its floating-point spacing is no longer
    /// small against the controller's time steps (see
    /// [`crate::config::TIME_RESOLUTION`]): node times, windows and tolerances
    /// would round by a visible fraction of a step.
    #[error(
        "state time t = {t} s is too large for time steps of {dt} s: the spacing of f64 near t \
         (about {spacing:e} s) must stay below 1e-3 of a step; send times from a recent epoch \
         (e.g. seconds since the session started)",
        spacing = f64::EPSILON * t.abs()
    )]
    TimeResolution {
        /// The refused time.
        t: f64,
        /// The smallest time step it was checked against: min(dt, sample_time).
        dt: f64,
    },
    /// The prediction or its adjoint went non-finite: the model blew up from this state.
    #[error("prediction diverged near t = {t}")]
    Diverged {
        /// Where it was noticed.
        t: f64,
    },
}

//! # sac-core: Sequential Action Control
//!
//! SAC (Ansari & Murphey, "Sequential Action Control: Closed-Form Optimal Control
//! for Nonlinear and Nonsmooth Systems") computes, at every sample, one action
//! (u, λ, τ): a constant control u applied for a duration λ around a time τ, in
//! closed form instead of by iterative optimization. One [`Sac::step`] is one pass
//! of the paper's Algorithm 1:
//!
//! 1. simulate the nominal trajectory x(t) under the committed schedule u₁ over
//!    [t₀, t₀ + T], integrating J₁ (eq. 12) alongside ([`rollout`]);
//! 2. integrate the adjoint ρ backward (eq. 5; with resets, eq. 40);
//! 3. form the schedule of infinitesimal optimal actions (eq. 8)
//!    u₂*(t) = (Λ + Rᵀ)⁻¹ [Λ u₁ + hᵀρ α_d], Λ = hᵀρρᵀh, and its mode insertion
//!    gradient dJ₁/dλ⁺ = ρᵀ h (u₂* − u₁) (eq. 4);
//! 4. choose τ by minimizing ‖u₂*‖ + dJ₁/dλ⁺ + (t − t₀)^β (eq. 17), or act at
//!    t₀ + t_calc;
//! 5. saturate u₂*(τ) (the Appendix: element-wise, vector scaling, or a box QP);
//! 6. search λ = ωᵏ Δt_init until the simulated cost falls by ΔJ_min;
//! 7. commit the action to the schedule, where it is both what the plant applies
//!    and the nominal control of the steps that follow.
//!
//! Hybrid impulsive models (Sec. IV) add guards and resets to the same [`Model`]
//! trait; only the rollout (event location) and the adjoint (its jump) change.
//!
//! ## Architecture invariants
//!
//! This crate is pure and synchronous: it knows nothing about tokio, Zenoh,
//! serde or wall-clock time. Time is the plant's and is always an argument.
//! After construction a step allocates nothing: every buffer lives in the
//! controller's workspace, sized from T/dt, the schedule capacity and the event
//! budget, every one computed in `f64` and checked against a cap of [`config`]
//! before it becomes a size. Sizes are static (const generics); [`erased`] is
//! the only place that handles run-time sizes, for the model registry.
//!
//! A step is bounded: [`SacConfig::validate`] caps its work
//! ([`config::MAX_STEP_WORK`]), [`Sac::step_until`] stops at a caller's
//! [`Deadline`] (the crate reads no clock), and a plant time too large for its
//! time steps is refused ([`SacError::TimeResolution`]).
//!
//! ## Layout
//!
//! - [`model`]: the [`Model`] trait (dynamics, Jacobian, guards, resets).
//! - [`cost`]: the tracking cost, its reference and barrier weights.
//! - [`config`]: SAC's parameters and their validation.
//! - [`sac`]: the controller and one step of Algorithm 1.
//! - [`deadline`]: how a caller interrupts a step ([`Sac::step_until`]).
//! - [`work`]: buffer sizes and a bound on one step's work ([`Work`]).
//! - [`rollout`], [`adjoint`], [`saturation`], [`schedule`]: its parts.
//! - [`terminal`], [`lqr`]: the linear-feedback catch near the goal.
//! - [`plant`]: simulating the controlled system itself.
//! - [`erased`]: run-time-sized wrappers for the registry boundary.

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod adjoint;
pub mod config;
pub mod cost;
pub mod deadline;
pub mod erased;
pub mod error;
mod grid;
pub mod lqr;
pub mod model;
pub mod plant;
pub mod rollout;
pub mod sac;
pub mod saturation;
pub mod schedule;
pub mod terminal;
#[cfg(test)]
mod test_models;
pub mod variation;
pub mod work;

pub use config::{AdjointKind, Alpha, ApplyWindow, Bounds, Fallback, LineSearch, SacConfig, Saturation, TimeSearch};
pub use cost::{Barrier, Cost, Penalty, Reference};
pub use deadline::{Deadline, NoDeadline};
pub use erased::{DynAction, DynController, DynModel, DynOutcome, DynPlant, DynScheduled, ErasedModel, ScheduleOf};
pub use error::{ConfigError, SacError};
pub use model::{Location, Matrix, Model, Vector, wrap_angle};
pub use plant::{ControlSource, Plant, PlantConfig};
pub use rollout::{Node, RolloutEnd};
pub use sac::{Action, Problem, Sac, StepOutcome, StepStatus};
pub use schedule::{Schedule, Scheduled};
pub use terminal::TerminalController;
pub use work::Work;

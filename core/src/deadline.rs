//! Deadlines: how a caller interrupts a step that runs too long.
//!
//! `sac-core` reads no clock: time is the plant's, and "too late" is the
//! caller's decision (a server that hosts many sessions knows its own budget,
//! its clock and its load; the algorithm does not). A [`Deadline`] is asked,
//! cheaply and at a bounded interval of work, whether the step should stop:
//! every 256 nodes of a rollout, every 256 nodes of the adjoint, before each
//! line-search trial and every 1024 nodes of the time search's scan. When it
//! has passed, [`crate::Sac::step_until`] returns `Ok` with
//! [`crate::StepStatus::Timeout`] and commits nothing.
//!
//! The number of calls a step makes depends only on its inputs, so a deadline
//! that counts calls (as the tests do) interrupts a step at the same point
//! every time.

use crate::error::SacError;

/// Whether the time allowed for a step is over. `passed` must be cheap (it is
/// called every few dozen node evaluations) and, once it returns true, should
/// keep returning true.
pub trait Deadline {
    /// True once the step should stop.
    fn passed(&self) -> bool;
}

/// The deadline that never passes: [`crate::Sac::step`] and
/// [`crate::Sac::step_at`] use it, so they always run to completion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct NoDeadline;

impl Deadline for NoDeadline {
    #[inline(always)]
    fn passed(&self) -> bool {
        false
    }
}

/// Any `Fn() -> bool` is a deadline, e.g. `|| Instant::now() >= until` in a
/// caller that has a clock.
impl<F: Fn() -> bool> Deadline for F {
    #[inline]
    fn passed(&self) -> bool {
        self()
    }
}

/// Why an inner loop stopped early: an error, or the deadline.
#[derive(Debug)]
pub(crate) enum Halt {
    /// A real failure, returned to the caller.
    Failed(SacError),
    /// The deadline passed: the step reports `Timeout`.
    Deadline,
}

impl From<SacError> for Halt {
    fn from(e: SacError) -> Self {
        Halt::Failed(e)
    }
}

/// Rollouts check the deadline every this many planned steps.
pub(crate) const ROLLOUT_CHECK: usize = 256;
/// The adjoint checks the deadline every this many nodes.
pub(crate) const ADJOINT_CHECK: usize = 256;
/// The time search's node scan checks the deadline every this many nodes.
pub(crate) const SCAN_CHECK: usize = 1024;

/// The result of a computation run without a deadline (it cannot time out).
pub(crate) fn unbounded<T>(r: Result<T, Halt>) -> Result<T, SacError> {
    match r {
        Ok(v) => Ok(v),
        Err(Halt::Failed(e)) => Err(e),
        Err(Halt::Deadline) => unreachable!("NoDeadline never passes"),
    }
}

//! # sac-cases: the paper's cases, run and judged
//!
//! Each case of the paper's evaluation (its section III) is a registry preset plus a duration, a metric
//! and a criterion ([`case`]). [`run`] closes the loop in process, [`trace`]
//! holds what a run records, and the `paper-cases` program prints the table,
//! JSON, CSVs and plots.

#![deny(missing_docs)]

pub mod analysis;
pub mod case;
pub mod plot;
pub mod replay;
pub mod report;
pub mod run;
pub mod sweep;
pub mod trace;

pub use case::{Case, Verdict, case, cases};
pub use run::{RunError, Setup, run_in_process};
pub use trace::{PlantSample, StepRecord, Trace};

//! What the benchmarks (`bench/`) and the suite's own tools share of the
//! command-line conventions (README.md, "Command-line conventions"): the end
//! of their `--help` (log default, exit codes) and the exit status of a run.

use std::process::ExitCode;

/// Runs `run`, exiting 1 if it panics (a runtime failure, not Rust's 101),
/// once unwinding has stopped the processes the run started; 0 otherwise.
pub fn exit_status(run: impl FnOnce()) -> ExitCode {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(_) => ExitCode::FAILURE,
    }
}

/// A benchmark's: it judges nothing.
pub const BENCH_AFTER_HELP: &str = "\
Logs: none of its own (no RUST_LOG); the report goes to stdout.

Exit status:
  0  success: the run completed (a benchmark reports its numbers and targets;
     a missed target is printed as missed, it does not fail the run)
  1  runtime failure: a process it starts does not come up, or the run panics
  2  usage error: a bad flag or value";

/// A test tool's (`sac-e2e-holder`, `sac-e2e-listen`).
pub const TOOL_AFTER_HELP: &str = "\
Logs: none (no RUST_LOG).

Exit status:
  0  success
  1  runtime failure: the Zenoh session, the create or the subscriber fails (a panic)
  2  usage error: a bad flag or value";

//! The end of `--help` the benchmarks (`bench/`) and the suite's own tools
//! share: their log default and exit codes (README.md, "Command-line
//! conventions", has the table for every binary).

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

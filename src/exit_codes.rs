//! The exit codes of the `vln` binary. Scripts and CI can rely on them; README lists them.

/// Done; for a check (`regress`, `validate`, `verify`, `models check`): it passed.
pub const SUCCESS: i32 = 0;
/// The command ran and its check failed: a regression, an invalid file, a changed digest, a
/// model that fails its contract.
pub const CHECK_FAILED: i32 = 1;
/// The command line is wrong: an unknown flag, a missing argument, a value out of range
/// (`--threads 10000`, `--limit 0`, `--tolerance nan`). Nothing was read or written.
pub const USAGE: i32 = 2;
/// An input cannot be used: a config, episodes file, scene capture, predictions file, model
/// folder or library that is missing or invalid, found before any episode ran.
pub const BAD_INPUT: i32 = 3;
/// A run failed after it started: the episodes finished so far are in the run folder, and
/// `--resume` continues it once the cause is fixed.
pub const RUN_FAILED: i32 = 4;

//! How the runner reports progress: the library calls a [`Reporter`], the CLI decides what a
//! person sees (a bar on a terminal, log lines in a batch job, nothing with `--quiet`).

use crate::results::EpisodeRecord;

/// Called from the runner's worker threads.
pub trait Reporter: Sync {
    /// A run starts: `total` episodes, `done` of them already in the folder (a resume).
    fn start(&self, _name: &str, _total: usize, _done: usize) {}
    /// An episode finished and its record is written.
    fn episode(&self, _record: &EpisodeRecord) {}
    /// The run's episodes are done (or it stopped on an error).
    fn finish(&self) {}
}

/// Reports nothing.
pub struct Silent;

impl Reporter for Silent {}

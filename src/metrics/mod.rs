//! VLN-CE's metrics (TL, NE, OSR, SR, SPL, nDTW, sDTW and friends) from recorded
//! trajectories, under the conventions of the codebases published numbers come from.

pub mod aggregate;
pub mod convention;
pub mod dtw;
pub mod episode;
pub mod paired;
pub mod waypoints;

pub use aggregate::{aggregate, aggregate_by, aggregate_outcomes, MetricSet, Summary};
pub use convention::{Convention, UnknownConvention};
pub use paired::{paired_difference, PairedDifference};
pub use episode::{score_episode, EpisodeMetrics, EpisodeTrace, MetricsError, Scoring, SplReference, SUCCESS_DISTANCE};

//! The closed-loop replay environment: VLN-CE's actions over a navigability map, with
//! observations from the nearest lattice node of a scene capture (or, for synthetic scenes,
//! rendered at the exact pose).

pub mod exact;
pub mod motion;
pub mod replay;
pub mod velocity;

pub use exact::PoseRenderer;
pub use replay::{Action, EndReason, Observation, ReplayEnv};
pub use velocity::{ActionSpace, ActionSpaceMismatch, VelocityControl};

//! What every pipeline perceives with: the views the replay serves (the 12-view panorama, the single forward camera), the
//! per-view encoders over the feature cache, the model folder they load from, and the
//! contracts of the shared encoders.

pub mod contracts;
pub mod forward;
pub mod model_dir;
pub mod panorama;

pub use forward::ForwardView;
pub use model_dir::ModelDir;
pub use panorama::{depth_metres, model_err, spatial_mean, stack, Panorama, ViewEncoder, ViewInput};

/// Views of a panorama (30 degrees apart).
pub const NUM_VIEWS: usize = 12;

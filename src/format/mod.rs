//! The on-disk formats: scene captures and episodes files, both MCAP (see docs/format.md).

pub mod capture;
pub mod channels;
pub mod cubemap;
pub mod episodes;
pub mod foxglove_frames;
pub mod manifest;
pub mod mcap_io;
pub mod error;
pub mod validate;
pub mod vlnce;

pub use error::FormatError;

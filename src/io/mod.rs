//! Files vistir reads and writes: TUM trajectories, CSV tables, grey PNG images, and run
//! folders that appear whole or not at all.

pub mod csv;
pub mod image;
pub mod output;
pub mod tum;

pub use output::StagedDir;

//! Files vistir reads and writes: TUM trajectories, CSV tables, and run folders that appear
//! whole or not at all.

pub mod csv;
pub mod output;
pub mod tum;

pub use output::StagedDir;

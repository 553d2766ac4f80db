//! Reports: plots now; tables, HTML and evidence manifests as the pipeline grows.

pub mod contact_sheet;
pub mod plots;

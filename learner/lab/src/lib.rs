//! The lab around the trainer (`quaid_learner`): the twin glue, the paper's experiment, tables
//! over runs, plots, validation on courses and renders — what the `quaid` command line is made
//! of. A robot that only trains needs none of it.

pub mod course;
pub mod experiment;
pub mod plot;
#[cfg(feature = "rerun")]
pub mod recording;
#[cfg(feature = "render")]
pub mod render;
pub mod report;
pub mod twin;
pub mod validate;

#![warn(missing_docs)]

//! The experiment runner of mpcvs: resolving scenes and episodes, running a
//! controller through an episode, the benchmark suite, tables and figures.
//!
//! The `mpcvs` binary is [`commands::main`]; the Python package drives the
//! same [`runner`] and [`report`] for controllers written in Python.
//!
//! Every file is written atomically (a temporary name, then a rename), and an
//! episode's directory holds a finished episode exactly when it holds a
//! `summary.json`, which is written last: interrupted runs resume.

pub mod commands;
pub mod config;
pub mod error;
pub mod font;
pub mod merge;
pub mod paper;
pub mod plot;
pub mod provenance;
pub mod report;
pub mod resolve;
pub mod runner;
pub mod shard;
pub mod stats;
mod timing;
pub mod video;

pub use error::CliError;

//! Visual-servoing agents and the perception they use.

pub mod depth;
mod error;
pub mod interaction;

pub use error::AgentError;

//! Visual-servoing agents and the perception they use.

mod error;
pub mod interaction;

pub use error::AgentError;

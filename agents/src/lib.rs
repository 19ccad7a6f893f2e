//! Visual-servoing agents and the perception they use.

pub mod perception;

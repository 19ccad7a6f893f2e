//! Visual-servoing agents and the perception they use.

//! The agents, one file each; register new ones in [`crate::agent::REGISTRY`].

pub mod cem_mpc;
pub mod dfvs;
pub mod mpc_lstm;
pub mod mpc_mlp;
pub mod photovs;
pub mod pose_regression;

//! `lcv`: centralized estimation and model-predictive control of recycling sorting lines
//! on the Longitudinal Control Volume (LCV) model.
//!
//! The modules follow the block diagram of a sorting line:
//! [`formulation`] (the files users edit) → [`model`] (the LCV step model) ←
//! [`infeed`] (what enters the belt); [`plant`] simulates the line; [`instance`] is one
//! MPC problem as a self-contained document; [`sim`] runs a plant open loop; [`cli`] is
//! the `lcv` command.

#![warn(missing_docs)]

pub mod cli;
pub mod control;
pub mod csvio;
pub mod error;
pub mod estimation;
pub mod forecast;
pub mod formulation;
pub mod harness;
pub mod infeed;
pub mod instance;
pub mod io;
pub mod model;
pub mod mpc;
pub mod paper;
pub mod perception;
pub mod plant;
pub mod report;
pub mod rng;
pub mod sim;
pub mod solvers;

pub use error::{Error, Result};

//! Sorting networks (issue 17): several LCV belts, each with its own speed, coupled by
//! transfers. A belt's discharge, or one station's picked stream, enters another belt's
//! infeed after a delay in steps, split by fractions (the rest leaves the line); merges
//! add; a recirculation back upstream needs a delay of at least one step.
//!
//! Usage: load a [`NetworkSpec`] (`formulations/network-*.toml`, schema in
//! `formulations/README.md`), resolve it with [`NetworkSpec::model`], then score a plan of
//! all belts' speed changes with [`net_rollout`] (one flat belt-major vector, see
//! [`model`]), get its exact gradient with [`net_value_and_gradient`], solve the joint
//! problem with [`solve`] (projected L-BFGS over the speed changes) or
//! [`speed::NetSpeedSolver`] (spectral projected gradient over the speeds), or run the closed loop with the controllers of [`control`], on
//! the true state or through a camera and Kalman filter per belt ([`observe`]).
//! [`scp::NetScpSolver`] is sequential convex programming on the joint problem (per-belt
//! linearisations coupled by the transfer flows, `formulations/CONVEX.md`);
//! [`relax::net_relaxation_bound`] bounds the value of every joint plan from above (the
//! single-belt relaxation per belt, tied by the transfer flows).

pub mod control;
pub mod gradient;
pub mod model;
pub mod observe;
pub mod relax;
pub mod scp;
pub mod solver;
pub mod spec;
pub mod speed;

pub use gradient::{net_value_and_gradient, NetGradWorkspace};
pub use model::{net_rollout, Edge, Energy, Feed, NetAccount, NetBelt, NetModel, NetPlant, NetState, NetWorkspace, Source};
pub use solver::{solve, NetProblem, NetSolveReport};
pub use spec::NetworkSpec;

//! A small LMI modelling layer over Clarabel's PSD cone and a dense interior-point method.
//!
//! The lemmas build [`AffineMatrix`] expressions; [`LmiProblem`] turns them into Clarabel's
//! standard form, or hands them to the dense method (`dense_ipm`). Nothing here knows about
//! robots.

mod dense_ipm;
mod expr;
mod problem;

pub(crate) use expr::{AffineExpr, AffineMatrix, Var, VarSpace};
pub(crate) use problem::{LmiProblem, SolverReport};
pub use problem::{Method, SolverSettings, Verdict};

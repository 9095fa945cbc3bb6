//! A small LMI modelling layer over Clarabel's PSD cone.
//!
//! The lemmas build [`AffineMatrix`] expressions; [`LmiProblem`] turns them into Clarabel's
//! standard form. Nothing here knows about robots.

mod expr;
mod problem;

pub(crate) use expr::{AffineExpr, AffineMatrix, Var, VarSpace};
pub(crate) use problem::{LmiProblem, SolverReport};
pub use problem::{SolverSettings, Verdict};

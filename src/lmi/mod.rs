//! A small LMI modelling layer over Clarabel's PSD cone.
//!
//! The lemmas build [`AffineMatrix`] expressions; [`LmiProblem`] turns them into Clarabel's
//! standard form. Nothing here knows about robots.

mod expr;
mod problem;

pub use expr::{AffineExpr, AffineMatrix, Var, VarSpace};
pub use problem::{LmiProblem, LmiSolution, PsdConstraint, SolverReport, SolverSettings, Verdict};

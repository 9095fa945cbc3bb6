//! pdc-gains: synthesis, certification and signing of PDC controller gains for wheeled mobile
//! robots (Takagi-Sugeno tracking-error model, Lemma 1-3 of the reference paper).
//!
//! The numerical core (everything but [`cli`]) does no I/O: plain types in, plain types out.

pub mod certificate;
pub mod certification;
pub mod cli;
pub mod lmi;
pub mod matrix;
pub mod polytope;
pub mod spec;
pub mod synthesis;

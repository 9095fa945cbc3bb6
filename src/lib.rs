//! pdc-gains: synthesis, certification and signing of PDC controller gains for wheeled mobile
//! robots (Takagi-Sugeno tracking-error model, Lemma 1-3 of the reference paper).
//!
//! The numerical core (everything but [`cli`]) does no I/O: plain types in, plain types out.

pub mod angle;
pub mod certificate;
pub mod certification;
pub mod cli;
pub mod lmi;
pub mod matrix;
pub mod plot;
pub mod polytope;
pub mod predictor;
pub mod request;
pub mod runtime;
pub mod simulation;
pub mod spec;
pub mod synthesis;
pub mod trajectory;

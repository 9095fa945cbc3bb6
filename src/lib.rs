//! pdc-gains: synthesis, certification and signing of PDC controller gains for wheeled mobile
//! robots (Takagi-Sugeno tracking-error model, Lemma 1-3 of the reference paper).
//!
//! The numerical core does no I/O: plain types in, plain types out. The service is a thin shell
//! around it: [`http`], [`signing`], [`store`], [`startup`], [`configuration`], [`telemetry`].

pub mod angle;
pub mod certificate;
pub mod certification;
pub mod cli;
pub mod configuration;
pub mod export;
pub mod http;
pub mod lmi;
pub mod matrix;
pub mod plot;
pub mod polytope;
pub mod predictor;
pub mod request;
pub mod runtime;
pub mod signing;
pub mod simulation;
pub mod spec;
pub mod startup;
pub mod store;
pub mod synthesis;
pub mod table;
pub mod telemetry;
pub mod trajectory;
pub mod verify;

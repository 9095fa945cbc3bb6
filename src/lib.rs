//! pdc-gains: the service and command line around [`pdc_core`], which does the numerics (from a
//! specification to a verified gain table) without I/O. Here: the command line ([`cli`]), HTTP
//! ([`http`]), signing keys ([`signing`]), the table store ([`store`]), TLS ([`tls`]), write tokens ([`tokens`]), and the process around
//! them ([`startup`], [`configuration`], [`telemetry`], [`blas`]).

pub mod cli;
pub mod configuration;
pub mod http;
pub mod signing;
pub mod startup;
pub mod store;
pub mod telemetry;
pub mod tls;
pub mod tokens;

//! pdc-core's integration tests, one binary (one link of the core and its dependencies instead
//! of one per file): each module checks a stage through the crate's public API against an
//! independent account (eigenvalues, exact arithmetic, the paper's figures, a second
//! implementation in C).

mod c_runtime;
mod coverage;
mod frontier;
mod layout;
mod properties;
mod trajectory;
mod verdict_measure;
mod verification;

/// Tables made by the pipeline alone, shared with the service's tests.
#[path = "../../../tests/common/tables.rs"]
mod tables;

/// The one policy for a tool a test needs (fail under CI, a named skip elsewhere), shared with
/// the service's tests.
#[path = "../../../tests/common/tools.rs"]
mod tools;

//! The hostile-client suite: each module reproduces one way a client (or the machine) once took
//! the service down or made it lie, and shows it no longer does. Every test is bounded in time
//! and in count, and talks to 127.0.0.1 only.

#[path = "../common/mod.rs"]
mod common;

mod connections;
mod keys;
mod storage;
mod work;

//! The hostile-client suite: each module reproduces one way a client (or the machine) once took
//! the service down or made it lie, and shows it no longer does. Every test is bounded in time
//! and in count, and talks to 127.0.0.1 only.

#[path = "../common/mod.rs"]
mod common;

/// Held by the tests that load both cores and time what the service answers meanwhile
/// (hundreds of sockets, 120 concurrent POSTs): run together they would time each other's load,
/// not the service's.
pub static LOADED: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

mod client;
mod connections;
mod keys;
mod limits;
mod logs;
mod reports;
mod storage;
mod work;

//! Black-box tests of the service: the real binary serving on 127.0.0.1, driven over HTTP (one
//! test binary, so the suite links once).

#[path = "../common/mod.rs"]
mod common;

mod design;
mod openapi;
mod pages;
mod pipeline;
mod refutation;
mod robot;
mod service;
mod transport;
mod verification;
mod writers;

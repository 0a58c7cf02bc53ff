//! The service and the command line over real HTTP and real processes, one test program:
//! each module is a former `tests/<name>.rs` (`cargo test --release --test service
//! <name>::` runs one). No test here asserts a latency tight enough for the others beside
//! it to matter; those that do are in `tests/reliability/` and `tests/stall.rs`, the
//! CPU-heavy sweeps in `tests/numerics/`.

#[path = "../common/mod.rs"]
mod common;

mod cli;
mod docs;
mod openapi;
mod page;
mod python_client;
mod regression;
mod report;
mod service;

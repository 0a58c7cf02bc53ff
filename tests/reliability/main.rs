//! The service's reliability (issue 14) on the real binary, one test program: each module
//! is a former `tests/<name>.rs` (`cargo test --release --test reliability <name>::` runs
//! one). These tests assert latencies and timeouts (a paced axis's median, connections
//! closed within their timeout), so they share their process only with each other, as
//! each file's own tests shared one before: never with the CPU-heavy sweeps of
//! `tests/numerics/`. `tests/stall.rs`, whose latencies must be the service's alone, stays
//! a program of its own.

#[path = "../common/mod.rs"]
mod common;

mod connections;
mod durability;
mod hardening;

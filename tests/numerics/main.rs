//! The numerics and the in-process checks, one test program: each module is a former
//! `tests/<name>.rs` (`cargo test --release --test numerics <name>::` runs one). Nothing
//! here starts a server or measures a latency, so the CPU-heavy sweeps (`production`,
//! `ident_*`, `property`, `fuzz_ingest`) share the process and its test threads freely.
//! One program instead of one per file: each linked the library and its dependencies
//! again (`BENCHMARKS.md`, "Set-up").

#[path = "../common/mod.rs"]
mod common;

mod architecture;
mod consistency;
mod cut_limits;
mod demo_axis;
mod disturbed;
mod fuzz_ingest;
mod ident_ekf;
mod ident_modal;
mod ident_rls;
mod ident_tracking;
mod identifiers;
mod ingest;
mod model;
mod observer;
mod observer_sim;
mod pipeline;
mod production;
mod property;
mod reader;
mod reference_data;
mod sim;
mod table1;

//! flexid identifies, online, the flexible dynamics of machine-tool feed axes and keeps a
//! state observer of the tool centre point (TCP) tuned to them.
//!
//! The axis is the two-mass model of `docs/model.md` §1 ([`model`]): a slide measured by the
//! linear scale, a headstock carrying the tool, a spring and a damper between them. The
//! modal parameters `wn, xi, M1, mu` are what flexid identifies.
//!
//! - [`model`]: the validated modal parameters, their physical form and the continuous
//!   matrices of the paper's equation (3).
//! - [`sim`]: a simulated axis whose resonance follows the slide position, with sensors,
//!   a cascade controller, set-points and excitation, driven by [`sim::Scenario`]s.
//! - [`lti`]: the ground floor of the numerics — ZOH/FOH discretisation, the DARE, pole
//!   placement, small linear algebra; [`sensors`]: the sensor figures.
//! - [`observer`]: the TCP observer and its hot swap; [`ident`]: the identifiers;
//!   [`pipeline`]: one axis's chain (validation, observer, identifiers, retuner, drift).
//! - [`exchange`]: the `t,u,f,ddy,y` CSV exchange format.
//!
//! ```
//! use flexid::model::ModalParams;
//! let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
//! assert!((p.resonance_rad_s() / p.wn() - 1.6f64.sqrt()).abs() < 1e-12);
//! assert!(ModalParams::from_fn_hz(40.0, 1.2, 50.0, 0.6).is_err());
//! ```

// The command line (the `flexid` binary's `main` is `cli::main`), in the library so that
// the binary is a few lines and the generic code the commands instantiate is compiled once,
// with the library (`BENCHMARKS.md`, "Set-up"). It has no unit tests (`tests/service/cli.rs`
// drives the binary): left out of the library's unit-test build, which it would only slow.
#[cfg(not(test))]
#[doc(hidden)]
pub mod cli;
pub mod exchange;
pub mod ident;
pub mod lti;
pub mod model;
pub mod observer;
pub mod pipeline;
pub mod report;
pub mod sample;
pub mod sensors;
pub mod service;
pub mod sim;

pub use model::{ModalParams, ParamError, PerParam, PhysicalParams};
pub use sample::Sample;

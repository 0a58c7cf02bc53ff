//! The TCP observer of the paper's equation (3), discretised (equation (6)), with its gain,
//! its hot swap, the paper's weaker variants and the sensitivity analysis of figure 5.
//!
//! ```
//! use flexid::model::ModalParams;
//! use flexid::observer::{GainDesign, ObserverSet, TcpObserver};
//! let params = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
//! let set = ObserverSet::design(params, 1e-4, &GainDesign::default()).unwrap();
//! assert!(set.poles.iter().all(|p| p.norm() < 1.0));
//! let mut observer = TcpObserver::new(set, 0.0);
//! let estimate = observer.step(&flexid::Sample { t: 0.0, u: 0.0, f: 0.0, ddy: Some(0.0), y: None });
//! assert_eq!(estimate.y, 0.0);
//! ```
//!
//! Architecture invariant: no IO, no async, no JSON here; the per-sample path
//! ([`TcpObserver::step`]) allocates nothing and takes no lock.

mod feedback;
pub mod sensitivity;
mod set;
mod tcp;

pub use crate::lti::{Dare, GainError, solve_dare, spectral_radius};
pub use crate::lti::{DiscretiseError, foh, zoh};
pub use crate::sensors::SensorNoise;
pub use feedback::ObserverFeedback;
pub use set::{GainDesign, ObserverError, ObserverSet};
pub use tcp::{EXTERNAL_FORCE_BANDWIDTH_HZ, ObserverSlot, TcpEstimate, TcpObserver, TcpState};

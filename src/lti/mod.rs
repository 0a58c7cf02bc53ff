//! The ground floor of the numerics: tools for linear time-invariant models that know
//! nothing of observers, identifiers or the simulator — zero- and first-order-hold
//! discretisation, the discrete algebraic Riccati equation, pole placement and the small
//! fixed-size linear algebra they share.
//!
//! Architecture invariant: `lti` imports nothing of the crate but `model`'s checks; the
//! observer and the identifiers build on it and never on each other.

pub mod discretise;
pub mod linalg;
pub mod place;
pub mod riccati;

pub use discretise::{DiscretiseError, foh, zoh};
pub use riccati::{Dare, GainError, solve_dare, spectral_radius};

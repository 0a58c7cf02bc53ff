//! The paper's experiments that are not the observer itself, kept beside the report that
//! quotes them:
//! - [`table1`]: table 1 on the simulated axis (acceleration feedback into the velocity
//!   loop: stiffness, damping, force-command noise) and the closed form it is checked
//!   against. It drives the simulator, which `observer` never imports.
//! - [`variants`]: the paper's weaker equation (1)/(2) and (7) observers, for comparison.

pub mod table1;
pub mod variants;

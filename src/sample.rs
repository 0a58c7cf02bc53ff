//! One sample of an axis's sensors: the unit every part of flexid exchanges.

/// What the sensors of one axis give at one instant, in SI units.
///
/// This is the row of the project's exchange format `t,u,f,ddy,y` (see
/// [`crate::exchange`]). Real machines may lack the accelerometer (`ddy`) or, more
/// often, the TCP reference encoder (`y`): those are `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time [s].
    pub t: f64,
    /// Slide position from the linear scale [m].
    pub u: f64,
    /// Motor force [N].
    pub f: f64,
    /// TCP acceleration from the accelerometer [m/s²].
    pub ddy: Option<f64>,
    /// TCP position from a reference encoder [m] (test beds only).
    pub y: Option<f64>,
}

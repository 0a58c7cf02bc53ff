//! The observer closing the loop of the simulated axis (`MODEL.md` section 6), through
//! the seam `sim` leaves: the estimated TCP position to the position loop and the
//! estimated TCP acceleration to the velocity loop (gain `Ka` in the controller).

use super::tcp::{TcpEstimate, TcpObserver};
use crate::sample::Sample;
use crate::sim::{Feedback, FeedbackSource};

/// Feeds the observer's estimates back into a simulated axis.
#[derive(Debug, Clone)]
pub struct ObserverFeedback {
    /// The observer, stepped once per sample.
    pub observer: TcpObserver,
    /// Feed `ŷ` to the position loop instead of the scale.
    pub position: bool,
    /// Feed `ŷ''` (the second row of `C x̂`) to the velocity loop.
    pub acceleration: bool,
    /// The last estimate.
    pub last: Option<TcpEstimate>,
}

impl ObserverFeedback {
    /// Wraps `observer`, feeding back what is asked.
    pub fn new(observer: TcpObserver, position: bool, acceleration: bool) -> Self {
        Self {
            observer,
            position,
            acceleration,
            last: None,
        }
    }
}

impl FeedbackSource for ObserverFeedback {
    fn feedback(&mut self, sample: &Sample) -> Feedback {
        let e = self.observer.step(sample);
        self.last = Some(e);
        Feedback {
            position_m: self.position.then_some(e.y),
            acceleration_m_s2: self.acceleration.then_some(e.ddy),
        }
    }
}

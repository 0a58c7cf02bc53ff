//! The observer closing the loop of the simulated axis (`docs/model.md` §5), through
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
    /// Feed the estimated TCP acceleration to the velocity loop.
    pub acceleration: bool,
    /// Feed back only the second row of `C x̂` (the spring acceleration, as the paper
    /// writes it) instead of `C x̂` plus the low-passed accelerometer residual. Without the external force the acceleration
    /// loop pushes *with* a TCP force instead of against it: kept to show that.
    pub spring_only: bool,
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
            spring_only: false,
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
            acceleration_m_s2: self.acceleration.then_some(if self.spring_only {
                e.ddy
            } else {
                e.ddy_total
            }),
        }
    }
}

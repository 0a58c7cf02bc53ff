//! `health` in an axis's answers: what looks wrong with its data, one entry per issue
//! with its own figures and the issue in words.

use crate::pipeline::{AxisPipeline, HealthIssue};
use serde::Serialize;

/// One thing wrong with an axis's data: `issue` and its own fields, and `detail` in words.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HealthEntry {
    /// The issue and its figures.
    #[serde(flatten)]
    pub issue: Issue,
    /// What it means, in words.
    pub detail: String,
}

/// The kinds of [`HealthEntry`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "issue", rename_all = "snake_case")]
pub enum Issue {
    /// A channel repeats bit for bit.
    Stuck {
        /// `f` or `ddy`.
        channel: &'static str,
        /// Time of the first repeated reading [s].
        since_t: f64,
        /// Readings so far.
        samples: u64,
    },
    /// Extreme input overflowed the observer, which restarted.
    ObserverRestarted {
        /// When [s].
        t: f64,
    },
    /// The accelerometer's sign is flipped against the scale.
    AccelerometerSignFlipped {
        /// Correlation with the scale's acceleration below 2 Hz.
        correlation: f64,
    },
    /// The accelerometer's gain is off against the scale.
    AccelerometerGain {
        /// The gain found.
        gain: f64,
    },
    /// The accelerometer is unrelated to the scale.
    AccelerometerUnrelated {
        /// Correlation with the scale's acceleration below 2 Hz.
        correlation: f64,
    },
    /// Something else about the accelerometer.
    Accelerometer,
    /// A force on the TCP: the EKF learns from the slide alone, nothing is retuned.
    TcpForce {
        /// Since when [s].
        since_t: f64,
    },
    /// A second mode above the first.
    SecondMode {
        /// Its frequency [Hz].
        hz: f64,
    },
}

impl From<&HealthIssue> for HealthEntry {
    fn from(h: &HealthIssue) -> Self {
        use crate::ident::consistency::Verdict;
        let issue = match *h {
            HealthIssue::Stuck {
                channel,
                since_t,
                samples,
            } => Issue::Stuck {
                channel,
                since_t,
                samples,
            },
            HealthIssue::ObserverRestarted { t } => Issue::ObserverRestarted { t },
            HealthIssue::Accelerometer { verdict } => match verdict {
                Verdict::SignFlipped { correlation } => {
                    Issue::AccelerometerSignFlipped { correlation }
                }
                Verdict::GainOff { gain } => Issue::AccelerometerGain { gain },
                Verdict::Unrelated { correlation } => Issue::AccelerometerUnrelated { correlation },
                Verdict::Undecided | Verdict::Consistent { .. } => Issue::Accelerometer,
            },
            HealthIssue::TcpForce { since_t } => Issue::TcpForce { since_t },
            HealthIssue::SecondMode { hz } => Issue::SecondMode { hz },
        };
        Self {
            issue,
            detail: h.to_string(),
        }
    }
}

/// What looks wrong with an axis's data now (empty: nothing).
pub fn health(p: &AxisPipeline) -> Vec<HealthEntry> {
    p.health().iter().map(HealthEntry::from).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::consistency::Verdict;
    use serde_json::json;

    #[test]
    fn health_entries_are_flat_with_their_issue_first_named() {
        let entry = |h: HealthIssue| serde_json::to_value(HealthEntry::from(&h)).unwrap();
        let stuck = HealthIssue::Stuck {
            channel: "ddy",
            since_t: 1.5,
            samples: 1200,
        };
        assert_eq!(
            entry(stuck),
            json!({"issue": "stuck", "channel": "ddy", "since_t": 1.5, "samples": 1200, "detail": stuck.to_string()})
        );
        let undecided = HealthIssue::Accelerometer {
            verdict: Verdict::Undecided,
        };
        assert_eq!(
            entry(undecided),
            json!({"issue": "accelerometer", "detail": undecided.to_string()})
        );
        let flipped = HealthIssue::Accelerometer {
            verdict: Verdict::SignFlipped { correlation: -0.9 },
        };
        assert_eq!(
            entry(flipped),
            json!({"issue": "accelerometer_sign_flipped", "correlation": -0.9, "detail": flipped.to_string()})
        );
    }
}

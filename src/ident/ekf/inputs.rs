//! The inputs as the filter uses them: the scale and the force through the
//! accelerometer's lag (`docs/model.md` §10.3), and, once a second mode is named, all three
//! signals kept below it (§12.5).

use super::Ekf;
use crate::ident::band::BandLimit;
use crate::sample::Sample;

impl Ekf {
    /// The sample `s` matched to the accelerometer's lag and band-limited below a named
    /// second mode. `bridged`: the interval since the previous sample is one the filter
    /// integrates over; after any other the lag and band filters restart with the motion
    /// states. Sets `band_engaged` when the watch names a mode at this sample.
    pub(super) fn condition(&mut self, s: &Sample, bridged: bool) -> Sample {
        let mut matched = *s;
        if let Some(lag) = &mut self.lag {
            if !bridged {
                lag.restart();
            }
            matched = lag.apply(s);
            if let Some(cubic) = &mut self.scale_lag {
                if !bridged {
                    cubic.restart();
                }
                matched.u = cubic.apply(s.t, s.u);
            }
        }
        // The matched force and acceleration watched for a second mode; once one is
        // named, all three signals below it.
        if self.watch.push(&matched) {
            let e = self.report();
            if !e.status.is_trusted() {
                self.watch.skip();
            } else if let Some(hz) = self.watch.check(&e.params) {
                self.band = Some(BandLimit::warmed(hz, self.watch.history()));
                self.band_engaged = true;
            }
        }
        match &mut self.band {
            Some(band) => {
                if !bridged {
                    band.restart();
                }
                band.apply(&matched)
            }
            None => matched,
        }
    }
}

//! What the load clients share: the recording they stream.

/// One request's or message's body.
pub type Body = Vec<u8>;
/// Any error of the load clients.
pub type Error = Box<dyn std::error::Error>;

/// The sample period of every load axis [s] (10 kHz).
pub const PERIOD_S: f64 = 1e-4;

/// The built-in `traverse` cut into `seconds` of packed little-endian f64 bodies
/// `t,u,f,ddy`, one per `batch_ms` (shared by every axis: the service cannot tell); the
/// samples in one body.
pub fn traverse_bodies(batch_ms: u64, seconds: f64) -> Result<(usize, Vec<Body>), Error> {
    let per_batch = (batch_ms as f64 * 1e-3 / PERIOD_S).round() as usize;
    let batches = (seconds * 1e3 / batch_ms as f64).floor() as usize;
    let scenario = flexid::sim::Scenario {
        duration_s: batches as f64 * per_batch as f64 * PERIOD_S + 0.01,
        ..flexid::sim::builtin::by_name("traverse").ok_or("no traverse")?
    };
    let samples: Vec<flexid::Sample> = flexid::sim::Simulator::new(&scenario)?
        .map(|r| r.sample)
        .collect();
    let bodies = samples
        .chunks(per_batch)
        .take(batches)
        .map(|c| {
            c.iter()
                .flat_map(|s| [s.t, s.u, s.f, s.ddy.unwrap_or(0.0)])
                .flat_map(f64::to_le_bytes)
                .collect()
        })
        .collect();
    Ok((per_batch, bodies))
}

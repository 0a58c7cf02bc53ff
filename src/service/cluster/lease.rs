//! Leases: each axis is applied by one worker at a time, the holder of its entry in the
//! bucket [`LEASES_BUCKET`](super::LEASES_BUCKET) ([`LeaseEntry`]: the worker's name and
//! when it lapses).
//!
//! - **Taken** by a compare-and-set on the entry's revision (`update` with the revision
//!   read, 0 for none): of two workers racing, one wins.
//! - **Renewed** every [`RENEW_EVERY`] the same way. The owner applies the axis's samples
//!   only until [`TTL`] − [`MARGIN`] after it *sent* its last successful renewal; another
//!   worker takes the lease only once it has seen the same revision unchanged for [`TTL`]
//!   on its own clock, which starts after that renewal was written. So the owner stops
//!   before anyone else starts, with no clocks compared across machines (only their rates,
//!   within [`MARGIN`] over [`TTL`]). A renewal refused (the revision moved) loses the axis
//!   at once.
//! - **Spread**: a worker takes at most one free lease per [`TICK`], and only once it has
//!   been free for [`STAGGER`] per axis it already owns: a worker with fewer axes gets
//!   there first, so new axes spread over the workers. A lapsed lease (a dead worker's)
//!   is taken [`TTL`] after its last renewal was seen, at once while the worker owns
//!   fewer than its fair share (the axes over the workers seen renewing within [`TTL`],
//!   itself included), [`STAGGER`] later per axis beyond it; as many per tick as the scan
//!   reaches, so that a dead worker's axes are taken over within about [`TTL`] plus a
//!   tick however many there are (with one per tick, a survivor took 5 axes in 10.7 s).
//!   Nothing is taken away from a worker that has more (no rebalancing). A read or a
//!   renewal that fails starts those clocks again: a lease is taken only once it has been
//!   seen unrenewed for [`TTL`] while the bucket answered (after a 10 s election, one worker
//!   had taken all six axes of the other, alive, at once).
//! - A lease naming this worker that it does not hold (it restarted with the same name)
//!   is taken back at once — but never while the task of a lease of this worker that was
//!   lost on that axis still runs: one process applies an axis from one task at a time
//!   (and [`Held::valid`] is asked again under the axis's ingest lock).
//! - The scan for leases to take reads at most [`SCAN_BUDGET`] per tick and goes on where
//!   it stopped, so that renewals keep their pace with hundreds of axes.
//! - **Let go** at shutdown and when its axis task ends (the axis deleted, or the
//!   cluster's snapshot moved under it): the entry is written with no worker, free for the
//!   others at once.
//!
//! Taking a lease starts the axis's task ([`super::ingest::own`]): it restores the axis
//! from the cluster's snapshot and replays its subject from there.

use super::wire::LeaseEntry;
use super::{Cluster, ingest};
use crate::service::AppState;
use async_nats::jetstream::kv::{Operation, UpdateErrorKind};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a lease holds unrenewed.
pub const TTL: Duration = Duration::from_secs(5);
/// How often the owner renews.
pub const RENEW_EVERY: Duration = Duration::from_secs(1);
/// How much sooner than [`TTL`] the owner stops applying after its last renewal.
pub const MARGIN: Duration = Duration::from_secs(1);
/// How often the leases are looked at.
pub const TICK: Duration = Duration::from_millis(500);
/// How much longer a worker waits before taking a free lease per axis it owns.
pub const STAGGER: Duration = Duration::from_millis(250);
/// How long one tick's scan for leases to take may read the bucket (one entry per axis
/// not owned, in series) before the renewals come round again.
pub const SCAN_BUDGET: Duration = Duration::from_millis(200);

/// A lease this worker holds, as its axis task sees it.
#[derive(Debug)]
pub struct Held {
    revision: AtomicU64,
    valid_until: Mutex<Instant>,
    lost: AtomicBool,
    /// The axis's task has restored it and caught up with its subject: what this worker
    /// serves of it (and publishes) is the owner's answer.
    ready: AtomicBool,
}

impl Held {
    fn new(revision: u64, sent_at: Instant) -> Self {
        Self {
            revision: AtomicU64::new(revision),
            valid_until: Mutex::new(sent_at + TTL - MARGIN),
            lost: AtomicBool::new(false),
            ready: AtomicBool::new(false),
        }
    }

    /// Whether the axis may still be applied: not lost, and within `TTL − MARGIN` of the
    /// last renewal sent.
    pub fn valid(&self) -> bool {
        !self.lost.load(Ordering::Acquire)
            && self
                .valid_until
                .lock()
                .map(|u| Instant::now() < *u)
                .unwrap_or(false)
    }

    /// The lease's revision (its fencing token).
    pub fn revision(&self) -> u64 {
        self.revision.load(Ordering::Acquire)
    }

    fn renewed(&self, revision: u64, sent_at: Instant) {
        self.revision.store(revision, Ordering::Release);
        if let Ok(mut u) = self.valid_until.lock() {
            *u = sent_at + TTL - MARGIN;
        }
    }

    /// The axis is no longer this worker's: its task stops before its next message.
    pub fn lose(&self) {
        self.lost.store(true, Ordering::Release);
    }

    /// The axis's task has restored the axis and caught up with its subject.
    pub fn set_ready(&self) {
        self.ready.store(true, Ordering::Release);
    }

    /// Whether this worker's copy is the owner's answer: the lease valid and the axis
    /// restored and caught up (a worker that has just taken an axis over answers, and
    /// publishes, nothing of it until then).
    pub fn serves(&self) -> bool {
        self.ready.load(Ordering::Acquire) && self.valid()
    }
}

/// A lease held, with its axis's task.
struct Owned {
    held: Arc<Held>,
    task: tokio::task::JoinHandle<()>,
    renewed: Instant,
}

/// A lease held by another worker (or by none), as last seen.
struct Seen {
    revision: u64,
    since: Instant,
    /// The worker the entry names (none: free).
    holder: Option<String>,
}

/// The bucket did not answer: what was seen of the others' leases no longer counts as
/// watched. Their clocks start again, so that after an outage (a NATS election) a lease
/// is taken only once it has been seen unrenewed for [`TTL`] with the bucket answering:
/// a worker alive through the outage renews first, and is not taken for dead.
fn blind(seen: &mut HashMap<String, Seen>) {
    let now = Instant::now();
    for s in seen.values_mut() {
        s.since = now;
    }
}

/// How much longer than [`TTL`] a worker owning `owned` axes waits before taking a lapsed
/// lease, `fair` being its share of the axes among the workers alive: none below it.
fn beyond_fair(owned: usize, fair: usize) -> Duration {
    if owned < fair {
        Duration::ZERO
    } else {
        STAGGER * (owned + 1 - fair) as u32
    }
}

/// This worker's share of `axes` among itself and the other workers seen renewing a lease
/// within [`TTL`].
fn fair_share<'a>(axes: usize, me: &str, seen: impl Iterator<Item = &'a Seen>) -> usize {
    let mut alive: Vec<&str> = seen
        .filter(|s| s.since.elapsed() < TTL)
        .filter_map(|s| s.holder.as_deref())
        .filter(|h| *h != me)
        .collect();
    alive.sort_unstable();
    alive.dedup();
    axes.div_ceil(alive.len() + 1).max(1)
}

fn entry_bytes(worker: &str) -> Vec<u8> {
    let now_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0);
    let e = LeaseEntry {
        worker: worker.to_string(),
        ttl_ms: TTL.as_millis() as u64,
        expires_at_ms: if worker.is_empty() {
            0
        } else {
            now_ms + TTL.as_millis() as u64
        },
    };
    serde_json::to_vec(&e).unwrap_or_default()
}

/// A stable spread of where each worker starts looking (so that two workers do not race
/// for the same axis first).
fn offset(worker: &str, n: usize) -> usize {
    let h = worker.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    });
    if n == 0 { 0 } else { (h % n as u64) as usize }
}

/// Keeps this worker's leases until the service closes, then lets them go.
pub async fn run(st: Arc<AppState>, cluster: Arc<Cluster>) {
    let me = cluster.config.worker.clone();
    let mut closing = st.closing.subscribe();
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut owned: HashMap<String, Owned> = HashMap::new();
    let mut seen: HashMap<String, Seen> = HashMap::new();
    // The tasks of leases lost, until they end: their axis is not taken again before
    // (two tasks of this process never apply one axis).
    let mut retiring: HashMap<String, tokio::task::JoinHandle<()>> = HashMap::new();
    // Where the scan for leases to take goes on at the next tick.
    let mut cursor: Option<usize> = None;
    loop {
        tokio::select! {
            _ = super::closed(&mut closing) => break,
            _ = tick.tick() => {}
        }
        let mut local: Vec<String> = st
            .axes
            .read()
            .map(|a| a.keys().cloned().collect())
            .unwrap_or_default();
        local.sort_unstable();

        // Tasks that ended (axis deleted, snapshot moved under it, lease run out) and
        // axes deleted: let go.
        let ended: Vec<String> = owned
            .iter()
            .filter(|(id, o)| o.task.is_finished() || local.binary_search(id).is_err())
            .map(|(id, _)| id.clone())
            .collect();
        for id in ended {
            if let Some(o) = owned.remove(&id) {
                o.held.lose();
                if !o.task.is_finished() {
                    // Its axis deleted (or created again): the task ends before the axis
                    // is taken here again.
                    retiring.insert(id.clone(), o.task);
                }
                release(&cluster, &id, o.held.revision()).await;
                tracing::info!(axis = %id, worker = %me, "lease let go");
            }
        }

        // Renewals, side by side.
        let due: Vec<(String, Arc<Held>)> = owned
            .iter()
            .filter(|(_, o)| o.renewed.elapsed() >= RENEW_EVERY)
            .map(|(id, o)| (id.clone(), o.held.clone()))
            .collect();
        let renewals = due.iter().map(|(id, held)| {
            let (cluster, me) = (&cluster, &me);
            async move {
                let sent_at = Instant::now();
                let r = cluster
                    .leases
                    .update(id, entry_bytes(me).into(), held.revision())
                    .await;
                (sent_at, r)
            }
        });
        let results = futures_util::future::join_all(renewals).await;
        for ((id, held), (sent_at, r)) in due.into_iter().zip(results) {
            match r {
                Ok(revision) => {
                    held.renewed(revision, sent_at);
                    if let Some(o) = owned.get_mut(&id) {
                        o.renewed = sent_at;
                    }
                }
                Err(e) if e.kind() == UpdateErrorKind::WrongLastRevision => {
                    held.lose();
                    if let Some(o) = owned.remove(&id) {
                        retiring.insert(id.clone(), o.task);
                    }
                    cluster.metrics.leases_lost.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(axis = %id, worker = %me, "lease lost (taken by another worker): no longer applied here");
                }
                Err(e) => {
                    tracing::warn!(axis = %id, error = %e, "lease not renewed; trying again");
                    blind(&mut seen);
                }
            }
        }

        retiring.retain(|_, task| !task.is_finished());

        // At most one free lease taken per tick (new axes spread one by one, the worker
        // with fewer first); lapsed ones, a dead worker's, as many as the scan reaches,
        // at once up to this worker's fair share. The scan is bounded in time: the
        // renewals above wait for it. It goes on where it stopped at the next tick.
        let fair = fair_share(local.len(), &me, seen.values());
        let mut took_free = false;
        let n = local.len();
        let start = cursor.take().unwrap_or_else(|| offset(&me, n)) % n.max(1);
        let scan_started = Instant::now();
        for k in 0..n {
            if scan_started.elapsed() >= SCAN_BUDGET {
                cursor = Some((start + k) % n);
                break;
            }
            let id = &local[(start + k) % n];
            if owned.contains_key(id) || retiring.contains_key(id) {
                continue;
            }
            let entry = match cluster.leases.entry(id.clone()).await {
                Ok(e) => e,
                Err(e) => {
                    tracing::warn!(axis = %id, error = %e, "cannot read the lease");
                    blind(&mut seen);
                    // The next tick goes on after it: one key that cannot be read does
                    // not keep the scan from the others.
                    cursor = Some((start + k + 1) % n);
                    break;
                }
            };
            let (revision, holder) = match entry {
                None => (0, None),
                Some(e) if e.operation == Operation::Put => {
                    let holder = serde_json::from_slice::<LeaseEntry>(&e.value)
                        .ok()
                        .map(|l| l.worker)
                        .filter(|w| !w.is_empty());
                    (e.revision, holder)
                }
                Some(e) => (e.revision, None),
            };
            let s = seen.entry(id.clone()).or_insert(Seen {
                revision,
                since: Instant::now(),
                holder: holder.clone(),
            });
            if s.revision != revision {
                *s = Seen {
                    revision,
                    since: Instant::now(),
                    holder: holder.clone(),
                };
            }
            let takeable = match &holder {
                None => !took_free && s.since.elapsed() >= STAGGER * owned.len() as u32,
                Some(w) if *w == me => true,
                Some(_) => s.since.elapsed() >= TTL + beyond_fair(owned.len(), fair),
            };
            if !takeable {
                continue;
            }
            let sent_at = Instant::now();
            match cluster
                .leases
                .update(id, entry_bytes(&me).into(), revision)
                .await
            {
                Ok(revision) => {
                    let held = Arc::new(Held::new(revision, sent_at));
                    let from = holder.clone().filter(|w| *w != me);
                    cluster
                        .metrics
                        .leases_acquired
                        .fetch_add(1, Ordering::Relaxed);
                    if from.is_some() {
                        cluster.metrics.takeovers.fetch_add(1, Ordering::Relaxed);
                    }
                    tracing::info!(axis = %id, worker = %me, from = from.as_deref().unwrap_or(""), revision, "lease taken");
                    let task = tokio::spawn(ingest::own(
                        st.clone(),
                        cluster.clone(),
                        id.clone(),
                        held.clone(),
                    ));
                    owned.insert(
                        id.clone(),
                        Owned {
                            held,
                            task,
                            renewed: sent_at,
                        },
                    );
                    seen.remove(id);
                    took_free |= holder.is_none();
                }
                Err(e) if e.kind() == UpdateErrorKind::WrongLastRevision => {
                    // Another worker was first.
                    tracing::debug!(axis = %id, "lease taken by another worker first");
                }
                Err(e) => {
                    tracing::warn!(axis = %id, error = %e, "cannot take the lease");
                    break;
                }
            }
        }
        seen.retain(|id, _| local.binary_search(id).is_ok());
        publish(&cluster, &owned);
    }
    // Closing: every axis task stops after its message, then the leases are let go.
    for o in owned.values() {
        o.held.lose();
    }
    for (id, o) in owned.drain() {
        let _ = o.task.await;
        release(&cluster, &id, o.held.revision()).await;
    }
    for (_, task) in retiring.drain() {
        let _ = task.await;
    }
    publish(&cluster, &owned);
}

/// The leases held, where `/metrics` and the parameter publisher read them.
fn publish(cluster: &Cluster, owned: &HashMap<String, Owned>) {
    if let Ok(mut o) = cluster.owned.write() {
        *o = owned
            .iter()
            .map(|(id, x)| (id.clone(), x.held.clone()))
            .collect();
    }
}

/// Lets a lease go (written with no worker, if it is still the one held).
async fn release(cluster: &Cluster, id: &str, revision: u64) {
    if let Err(e) = cluster
        .leases
        .update(id, entry_bytes("").into(), revision)
        .await
    {
        tracing::debug!(axis = %id, error = %e, "lease not let go (it lapses)");
    }
    if let Ok(mut lag) = cluster.metrics.lag.lock() {
        lag.remove(id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lease_lapses_for_its_owner_a_margin_before_the_others() {
        let sent = Instant::now();
        let h = Held::new(7, sent);
        assert!(h.valid());
        assert_eq!(h.revision(), 7);
        h.renewed(9, sent);
        assert_eq!(h.revision(), 9);
        let old = Held::new(1, sent - (TTL - MARGIN));
        assert!(!old.valid(), "past TTL − MARGIN the owner stops");
        h.lose();
        assert!(!h.valid());
        assert!(TTL > MARGIN + RENEW_EVERY * 2, "two renewals may fail");
        assert!(
            TICK + SCAN_BUDGET + RENEW_EVERY * 2 < TTL - MARGIN,
            "a tick's scan leaves room for two renewals"
        );
    }

    #[test]
    fn a_dead_worker_s_axes_go_at_once_up_to_each_survivor_s_share() {
        let now = Instant::now();
        let entry = |holder: &str, age_s: f64| Seen {
            revision: 1,
            since: now - Duration::from_secs_f64(age_s),
            holder: Some(holder.to_string()),
        };
        // b renews (seen 0.5 s ago), a is dead (6 s), c holds nothing (invisible).
        let seen = [
            entry("a", 6.0),
            entry("a", 6.0),
            entry("b", 0.5),
            entry("b", 0.2),
        ];
        assert_eq!(fair_share(12, "me", seen.iter()), 6, "me and b");
        assert_eq!(fair_share(12, "b", seen.iter()), 12, "b alone");
        assert_eq!(beyond_fair(3, 6), Duration::ZERO);
        assert_eq!(beyond_fair(6, 6), STAGGER);
        assert_eq!(beyond_fair(8, 6), STAGGER * 3);
        assert_eq!(fair_share(0, "me", seen.iter()), 1);
    }

    #[test]
    fn workers_start_looking_at_different_axes() {
        assert!(offset("w1", 6) < 6);
        assert_eq!(offset("w", 0), 0);
        let starts: std::collections::BTreeSet<_> =
            ["w1", "w2", "w3"].iter().map(|w| offset(w, 1000)).collect();
        assert_eq!(starts.len(), 3);
    }
}

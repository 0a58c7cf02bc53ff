//! Group commit: the snapshot commits of several axes in one transaction, one fsync.
//!
//! A caller of [`Store::commit_snapshot`](super::Store::commit_snapshot) queues its
//! [`Job`] (serialised before, outside every lock). When no group is in flight it leads:
//! it takes every queued job, runs them in one `IMMEDIATE` transaction on the store's
//! connection (taken like every other write), each job inside its own savepoint, commits
//! once, hands each job its result and wakes the others. Jobs queued meanwhile form the
//! next group, led by one of their callers. No thread of its own.
//!
//! - A job that fails (the axis's generation gone, a statement refused) is rolled back to
//!   its savepoint alone: the other jobs of its group still commit.
//! - When the transaction itself fails (the commit, its start, or SQLite rolling it back
//!   whole, as it may on a full disk or an I/O error), every job of the group gets that
//!   error: nothing is acknowledged that is not on disk.
//! - A caller returns only once the transaction holding its job has committed (or
//!   failed), with its own result.

use super::{AlarmRow, Retention, Store};
use crate::service::error::StoreError;
use rusqlite::{Connection, OptionalExtension, Transaction, TransactionBehavior, params};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};

/// One snapshot commit, serialised: everything the leader writes for its caller.
pub(super) struct Job {
    pub id: String,
    pub generation: u64,
    pub t: f64,
    pub samples: u64,
    /// The [`SnapshotRecord`](super::SnapshotRecord) as JSON.
    pub record: String,
    /// `(t, version, params as JSON)`.
    pub swaps: Vec<(f64, u64, String)>,
    pub alarms: Vec<AlarmRow>,
    /// The retention in force when the job was queued.
    pub keep: Retention,
}

/// What group commit has done since the store opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CommitStats {
    /// Transactions begun for snapshot commits (one per group).
    pub transactions: u64,
    /// Snapshot commits taken into them (jobs, whatever their result).
    pub snapshots: u64,
    /// The most jobs one transaction held.
    pub largest_group: u64,
}

#[derive(Default)]
struct Queue {
    next_ticket: u64,
    queued: Vec<(u64, Job)>,
    /// Results of run jobs whose callers have not taken them yet.
    results: HashMap<u64, Result<(), StoreError>>,
    /// A leader is running a group.
    in_flight: bool,
}

/// The queue of snapshot commits and the condition its callers wait on.
///
/// The queue's mutex is held only to push, take or hand over results (never across
/// SQLite): a panic cannot leave it half-changed, so a poisoned lock is taken as it is.
#[derive(Default)]
pub(super) struct GroupCommit {
    queue: Mutex<Queue>,
    done: Condvar,
    transactions: AtomicU64,
    snapshots: AtomicU64,
    largest_group: AtomicU64,
}

/// The leader's duty to hand results over, kept when it unwinds: every job of its group
/// then ends with [`StoreError::Poisoned`] (none waits for ever) and the next group can
/// be led.
struct Lead<'a> {
    group: &'a GroupCommit,
    tickets: Vec<u64>,
}

impl Drop for Lead<'_> {
    fn drop(&mut self) {
        if self.tickets.is_empty() {
            return;
        }
        let mut q = self.group.lock();
        for t in self.tickets.drain(..) {
            q.results.insert(t, Err(StoreError::Poisoned));
        }
        q.in_flight = false;
        self.group.done.notify_all();
    }
}

impl GroupCommit {
    fn lock(&self) -> MutexGuard<'_, Queue> {
        self.queue.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// What has been done so far.
    pub(super) fn stats(&self) -> CommitStats {
        CommitStats {
            transactions: self.transactions.load(Ordering::Relaxed),
            snapshots: self.snapshots.load(Ordering::Relaxed),
            largest_group: self.largest_group.load(Ordering::Relaxed),
        }
    }

    /// Whether a group is in flight, and how many jobs wait for the next.
    #[cfg(test)]
    fn pending(&self) -> (bool, usize) {
        let q = self.lock();
        (q.in_flight, q.queued.len())
    }

    /// Commits `job` with whatever else is queued (on `conn`, the store's connection):
    /// its own result, once the transaction that held it has committed or failed.
    pub(super) fn submit(&self, job: Job, conn: &Mutex<Connection>) -> Result<(), StoreError> {
        let mut q = self.lock();
        let ticket = q.next_ticket;
        q.next_ticket += 1;
        q.queued.push((ticket, job));
        loop {
            if let Some(result) = q.results.remove(&ticket) {
                return result;
            }
            if !q.in_flight {
                // Lead: this caller's job is still queued (no group took it, or its
                // result would be there).
                q.in_flight = true;
                let jobs = std::mem::take(&mut q.queued);
                drop(q);
                let mut lead = Lead {
                    group: self,
                    tickets: jobs.iter().map(|(t, _)| *t).collect(),
                };
                let results = self.run(conn, &jobs);
                q = self.lock();
                q.results
                    .extend(std::mem::take(&mut lead.tickets).into_iter().zip(results));
                q.in_flight = false;
                self.done.notify_all();
                continue;
            }
            q = self.done.wait(q).unwrap_or_else(PoisonError::into_inner);
        }
    }

    /// One group in one transaction: a result per job, in order.
    fn run(&self, conn: &Mutex<Connection>, jobs: &[(u64, Job)]) -> Vec<Result<(), StoreError>> {
        let n = jobs.len() as u64;
        self.transactions.fetch_add(1, Ordering::Relaxed);
        self.snapshots.fetch_add(n, Ordering::Relaxed);
        self.largest_group.fetch_max(n, Ordering::Relaxed);
        let written = match conn.lock() {
            Ok(mut c) => write_group(&mut c, jobs),
            Err(_) => Err(StoreError::Poisoned),
        };
        match written {
            Ok(results) => results,
            Err(e) => {
                tracing::error!(jobs = n, error = %e, "group commit failed");
                jobs.iter().map(|_| Err(replicate(&e))).collect()
            }
        }
    }
}

/// The jobs in one `IMMEDIATE` transaction, each in its savepoint; `Err` when the
/// transaction as a whole did not commit (then no job did).
fn write_group(
    c: &mut Connection,
    jobs: &[(u64, Job)],
) -> Result<Vec<Result<(), StoreError>>, StoreError> {
    let mut tx = c.transaction_with_behavior(TransactionBehavior::Immediate)?;
    let mut results = Vec::with_capacity(jobs.len());
    for (_, job) in jobs {
        results.push(write_in_savepoint(&mut tx, job)?);
    }
    tx.commit()?;
    Ok(results)
}

/// One job in a savepoint of `tx`: `Ok(Ok)` written (the savepoint released), `Ok(Err)`
/// the job failed and its savepoint was rolled back alone; `Err` when the transaction
/// cannot go on: SQLite rolled all of it back (it may on `SQLITE_FULL`, `SQLITE_IOERR`,
/// ...: the jobs before are undone too), or releasing or rolling back the savepoint
/// failed (what it left is not known, so no job of the group commits).
fn write_in_savepoint(
    tx: &mut Transaction<'_>,
    job: &Job,
) -> Result<Result<(), StoreError>, StoreError> {
    let sp = tx.savepoint()?;
    match write(&sp, job) {
        Ok(()) => {
            sp.commit()?;
            Ok(Ok(()))
        }
        Err(e) if sp.is_autocommit() => Err(e),
        Err(e) => {
            // Rolled back as it is dropped, with the rollback's own error seen.
            sp.finish()?;
            Ok(Err(e))
        }
    }
}

/// One job's rows, for the axis's current generation only, and its axis's pruning.
fn write(c: &Connection, job: &Job) -> Result<(), StoreError> {
    let id = job.id.as_str();
    let stored: Option<i64> = c
        .query_row(
            "SELECT generation FROM axes WHERE id = ?1",
            params![id],
            |r| r.get(0),
        )
        .optional()?;
    if stored != Some(job.generation as i64) {
        return Err(StoreError::Gone(id.to_string()));
    }
    c.prepare_cached(
        "INSERT OR REPLACE INTO snapshots (axis, t, samples, params) VALUES (?1, ?2, ?3, ?4)",
    )?
    .execute(params![id, job.t, job.samples as i64, job.record])?;
    let mut swap =
        c.prepare_cached("INSERT INTO swaps (axis, t, version, params) VALUES (?1, ?2, ?3, ?4)")?;
    for (t, version, text) in &job.swaps {
        swap.execute(params![id, t, *version as i64, text])?;
    }
    let mut alarm = c.prepare_cached(
        "INSERT INTO alarms (axis, t, parameter, z, expected, observed, position_m) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
    )?;
    for a in &job.alarms {
        alarm.execute(params![
            id,
            a.t,
            a.parameter,
            a.z,
            a.expected,
            a.observed,
            a.position_m
        ])?;
    }
    Store::prune(c, id, job.t, &job.keep)?;
    Ok(())
}

/// The same failure for another job of the group (`StoreError` is not `Clone`): SQLite's
/// code, message and so [`StoreError::failure`] kept; what is not SQLite's becomes a
/// generic SQLite error with the message.
fn replicate(e: &StoreError) -> StoreError {
    match e {
        StoreError::Sqlite(rusqlite::Error::SqliteFailure(f, m)) => {
            StoreError::Sqlite(rusqlite::Error::SqliteFailure(*f, m.clone()))
        }
        StoreError::Poisoned => StoreError::Poisoned,
        StoreError::Gone(id) => StoreError::Gone(id.clone()),
        other => StoreError::Sqlite(rusqlite::Error::SqliteFailure(
            rusqlite::ffi::Error::new(rusqlite::ffi::SQLITE_ERROR),
            Some(other.to_string()),
        )),
    }
}

#[cfg(test)]
mod tests;

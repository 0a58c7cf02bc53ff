//! The pipeline's lock, handed to the threads waiting for it between two chunks of a batch.
//!
//! `std::sync::Mutex` is not fair: an applier that lets its guard go after a chunk and
//! locks again at once takes the lock back before a woken waiter runs, so that a reader
//! (`/estimates`, `/observer`, a delete…) waited for the whole batch. [`HandOff::lock`]
//! counts the threads blocked on the lock; the applier, between two chunks, calls
//! [`HandOff::hand_off`], which yields while any is counted (at most [`HAND_OFF`]), so that
//! each waiter waits for about one chunk.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{LockResult, Mutex, MutexGuard, TryLockError, TryLockResult};
use std::time::{Duration, Instant};

/// The longest an applier leaves the lock to its waiters between two chunks.
pub const HAND_OFF: Duration = Duration::from_millis(2);

/// A mutex whose holder in a loop (the applier) can let the threads waiting for it go
/// first.
#[derive(Debug)]
pub struct HandOff<T> {
    inner: Mutex<T>,
    /// Threads in [`HandOff::lock`] that found the lock taken and wait for it.
    waiting: AtomicUsize,
}

/// Takes one off the waiters' count when dropped (also on a panic).
struct Waiting<'a>(&'a AtomicUsize);

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

impl<T> HandOff<T> {
    /// `value` behind the lock.
    pub fn new(value: T) -> Self {
        Self {
            inner: Mutex::new(value),
            waiting: AtomicUsize::new(0),
        }
    }

    /// Locks, counted among the waiters while the lock is taken: every site but the
    /// applier's loop locks here, so that the applier hands the lock over between chunks.
    pub fn lock(&self) -> LockResult<MutexGuard<'_, T>> {
        match self.inner.try_lock() {
            Ok(g) => return Ok(g),
            Err(TryLockError::Poisoned(e)) => return Err(e),
            Err(TryLockError::WouldBlock) => {}
        }
        self.waiting.fetch_add(1, Ordering::SeqCst);
        let _waiting = Waiting(&self.waiting);
        self.inner.lock()
    }

    /// The lock if it is free now, never waiting (and not counted).
    pub fn try_lock(&self) -> TryLockResult<MutexGuard<'_, T>> {
        self.inner.try_lock()
    }

    /// The applier's lock: not counted (it is the one that hands over).
    pub fn lock_applier(&self) -> LockResult<MutexGuard<'_, T>> {
        self.inner.lock()
    }

    /// Called by the applier with its guard dropped, between two chunks: yields while a
    /// thread waits for the lock, for at most [`HAND_OFF`], so that the waiters take it
    /// before the applier's next chunk. Returns at once when none waits.
    pub fn hand_off(&self) {
        if self.waiting.load(Ordering::SeqCst) == 0 {
            return;
        }
        let end = Instant::now() + HAND_OFF;
        while self.waiting.load(Ordering::SeqCst) > 0 && Instant::now() < end {
            std::thread::yield_now();
        }
    }

    /// Threads waiting for the lock now.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    /// An applier holding the lock 5 ms per chunk for 200 chunks (1 s), taking it again at
    /// once after each: the slowest of a reader's locks, with and without the hand-off [ms].
    fn slowest_wait(hand_off: bool) -> f64 {
        let lock = Arc::new(HandOff::new(0u64));
        let done = Arc::new(AtomicBool::new(false));
        let applier = {
            let (lock, done) = (lock.clone(), done.clone());
            std::thread::spawn(move || {
                for _ in 0..200 {
                    let mut g = lock.lock_applier().unwrap();
                    let t = Instant::now();
                    while t.elapsed() < Duration::from_millis(5) {
                        *g += 1;
                    }
                    drop(g);
                    if hand_off {
                        lock.hand_off();
                    }
                }
                done.store(true, Ordering::SeqCst);
            })
        };
        // Once the applier runs.
        while lock.try_lock().is_ok_and(|g| *g == 0) {
            std::thread::yield_now();
        }
        let mut slowest: f64 = 0.0;
        while !done.load(Ordering::SeqCst) {
            let t = Instant::now();
            drop(lock.lock().unwrap());
            slowest = slowest.max(t.elapsed().as_secs_f64() * 1e3);
            std::thread::sleep(Duration::from_millis(1));
        }
        applier.join().unwrap();
        assert_eq!(lock.waiting(), 0);
        slowest
    }

    #[test]
    fn a_reader_waits_for_about_one_chunk_not_the_whole_batch() {
        let with = slowest_wait(true);
        let without = slowest_wait(false);
        println!("slowest reader's wait: {with:.1} ms with the hand-off, {without:.1} ms without");
        // One chunk is 5 ms; the whole batch 1 s. Bounded well below the batch, loaded
        // machine allowed for.
        assert!(
            with < 200.0,
            "slowest wait {with:.1} ms with the hand-off (a chunk is 5 ms)"
        );
    }

    #[test]
    fn the_waiters_count_goes_back_to_zero() {
        let lock = Arc::new(HandOff::new(()));
        let g = lock.lock_applier().unwrap();
        let waiter = {
            let lock = lock.clone();
            std::thread::spawn(move || drop(lock.lock().unwrap()))
        };
        let t = Instant::now();
        while lock.waiting() == 0 && t.elapsed() < Duration::from_secs(5) {
            std::thread::yield_now();
        }
        assert_eq!(lock.waiting(), 1);
        drop(g);
        lock.hand_off();
        waiter.join().unwrap();
        assert_eq!(lock.waiting(), 0);
        lock.hand_off();
    }
}

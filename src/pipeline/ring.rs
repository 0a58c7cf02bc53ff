//! A bounded log numbered in the order of arrival: the newest `capacity` entries are kept,
//! every entry ever pushed is counted, and a reader asks for what came since the number it
//! saw last. The pipeline's events and its swap log are two of these.

use std::collections::VecDeque;

/// The newest entries of a sequence, each with its number (0 for the first ever pushed).
#[derive(Debug, Clone)]
pub struct SeqRing<T> {
    items: VecDeque<T>,
    capacity: usize,
    pushed: u64,
}

impl<T: Clone> SeqRing<T> {
    /// An empty ring keeping at most `capacity` entries (at least one).
    pub fn new(capacity: usize) -> Self {
        Self {
            items: VecDeque::new(),
            capacity: capacity.max(1),
            pushed: 0,
        }
    }

    /// Appends an entry (dropping the oldest when full); returns its number.
    pub fn push(&mut self, item: T) -> u64 {
        if self.items.len() == self.capacity {
            self.items.pop_front();
        }
        self.items.push_back(item);
        self.pushed += 1;
        self.pushed - 1
    }

    /// Entries ever pushed: the number the next one will have.
    pub fn total(&self) -> u64 {
        self.pushed
    }

    /// The kept entries numbered `from` or later, with their numbers, oldest first.
    pub fn since(&self, from: u64) -> impl DoubleEndedIterator<Item = (u64, &T)> {
        let first = self.pushed - self.items.len() as u64;
        let skip = from.saturating_sub(first).min(self.items.len() as u64) as usize;
        self.items
            .iter()
            .enumerate()
            .skip(skip)
            .map(move |(i, e)| (first + i as u64, e))
    }

    /// The kept entries, oldest first.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = &T> {
        self.items.iter()
    }

    /// The newest entry.
    pub fn last(&self) -> Option<&T> {
        self.items.back()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_survive_dropping_the_oldest() {
        let mut r = SeqRing::new(3);
        for v in 0..5 {
            assert_eq!(r.push(v * 10), v);
        }
        assert_eq!(r.total(), 5);
        let kept: Vec<_> = r.since(0).map(|(n, v)| (n, *v)).collect();
        assert_eq!(kept, [(2, 20), (3, 30), (4, 40)]);
        let newer: Vec<_> = r.since(4).map(|(n, _)| n).collect();
        assert_eq!(newer, [4]);
        assert_eq!(r.since(5).count(), 0);
        assert_eq!(r.since(99).count(), 0);
    }
}

//! Calendar event queue (G. Paul, J. Comput. Phys. 224 (2007) 1005, "A
//! complexity O(1) priority queue for event driven molecular dynamics").
//!
//! One key per item (here: per disk, its next event time). Time is cut into
//! buckets of equal width; bucket `a` holds the items with keys in
//! `[origin + a w, origin + (a + 1) w)`. `n_buckets` consecutive buckets
//! starting at the current one (a "year") live in a ring of intrusive doubly
//! linked lists; later keys wait in an overflow list that is pulled into the
//! ring whenever the current bucket enters a new year. The minimum is found by
//! scanning the current bucket (about one item when the width matches the
//! event rate), so `set` and `min` are O(1) on average instead of the
//! O(log N) of a tree.
//!
//! The queue is exact for any sequence of keys: a key below the current
//! bucket goes into the current bucket, so the minimum of the current bucket
//! is always the global minimum. Ties go to the item met first in the list,
//! which depends only on the sequence of operations (deterministic).

const NIL: u32 = u32::MAX;

/// Adding 2^52 to a float in [0, 2^51) leaves its nearest integer in the low
/// mantissa bits: a bucket index without a saturating float-to-int cast.
const ROUND_MAGIC: f64 = 4_503_599_627_370_496.0;
const MANTISSA: usize = (1 << 52) - 1;

/// An item: its key and its place in an intrusive doubly linked list.
#[derive(Debug, Clone, Copy)]
struct Node {
    key: f64,
    /// The list: a ring slot, or `overflow` for the overflow list.
    list: u32,
    next: u32,
    prev: u32,
}

/// Exact priority queue over items `0..n` with one `f64` key each.
#[derive(Debug, Clone)]
pub(super) struct CalendarQueue {
    nodes: Vec<Node>,
    /// Heads of the ring lists, then of the overflow list.
    head: Vec<u32>,
    mask: usize,
    overflow: u32,
    origin: f64,
    inv_width: f64,
    /// Absolute index of the current bucket, and as a float.
    cur: usize,
    cur_f: f64,
    /// Bucket positions from here on are beyond the ring (cur + n_buckets).
    ring_end: f64,
    /// Calls of `set`, and those that moved the item to another list
    /// (diagnostics for the cost model; never reset).
    pub(super) sets: u64,
    pub(super) relinks: u64,
}

impl CalendarQueue {
    /// A queue of `n_items` items, all with key +inf, over a ring of
    /// `n_buckets` (rounded up to a power of two) buckets of width 1.
    pub(super) fn new(n_items: usize, n_buckets: usize) -> Self {
        let nb = n_buckets.next_power_of_two().max(2);
        let mut q = CalendarQueue {
            nodes: vec![Node { key: f64::INFINITY, list: 0, next: NIL, prev: NIL }; n_items],
            head: vec![NIL; nb + 1],
            mask: nb - 1,
            overflow: nb as u32,
            origin: 0.0,
            inv_width: 1.0,
            cur: 0,
            cur_f: 0.0,
            ring_end: 0.0,
            sets: 0,
            relinks: 0,
        };
        q.reset(0.0, 1.0);
        q
    }

    fn set_cur(&mut self, cur: usize) {
        self.cur = cur;
        self.cur_f = cur as f64;
        self.ring_end = self.cur_f + (self.mask + 1) as f64;
    }

    /// Sets every key to +inf and restarts the calendar at time `origin`
    /// with buckets of `width` (> 0).
    pub(super) fn reset(&mut self, origin: f64, width: f64) {
        debug_assert!(width > 0.0 && width.is_finite());
        self.origin = origin;
        self.inv_width = 1.0 / width;
        self.set_cur(0);
        self.head.fill(NIL);
        let n = self.nodes.len();
        let overflow = self.overflow;
        for (i, node) in self.nodes.iter_mut().enumerate() {
            *node = Node {
                key: f64::INFINITY,
                list: overflow,
                prev: if i == 0 { NIL } else { i as u32 - 1 },
                next: if i + 1 == n { NIL } else { i as u32 + 1 },
            };
        }
        if n > 0 {
            self.head[overflow as usize] = 0;
        }
    }

    /// Current key of item i.
    #[inline(always)]
    pub(super) fn key(&self, i: usize) -> f64 {
        self.nodes[i].key
    }

    /// The list an item with this key belongs in now. Buckets are numbered by
    /// the nearest integer of (key - origin) / width (monotone in the key,
    /// which is all the ordering needs); +inf and NaN go to the overflow list.
    #[inline(always)]
    fn list_for(&self, key: f64) -> u32 {
        let x = (key - self.origin) * self.inv_width;
        if x < self.ring_end {
            // Below the current bucket: into the current bucket.
            let x = if x > self.cur_f { x } else { self.cur_f };
            let bucket = (x + ROUND_MAGIC).to_bits() as usize & MANTISSA;
            if bucket - self.cur <= self.mask {
                return (bucket & self.mask) as u32;
            }
        }
        self.overflow
    }

    #[inline(always)]
    fn unlink(&mut self, i: usize) {
        let Node { list, next, prev, .. } = self.nodes[i];
        if prev == NIL {
            self.head[list as usize] = next;
        } else {
            self.nodes[prev as usize].next = next;
        }
        if next != NIL {
            self.nodes[next as usize].prev = prev;
        }
    }

    #[inline(always)]
    fn link(&mut self, i: usize, list: u32) {
        let h = self.head[list as usize];
        let node = &mut self.nodes[i];
        node.next = h;
        node.prev = NIL;
        node.list = list;
        if h != NIL {
            self.nodes[h as usize].prev = i as u32;
        }
        self.head[list as usize] = i as u32;
    }

    /// Sets item i's key.
    #[inline]
    pub(super) fn set(&mut self, i: usize, key: f64) {
        self.sets += 1;
        let new = self.list_for(key);
        let node = &mut self.nodes[i];
        node.key = key;
        if new == node.list {
            return;
        }
        self.relinks += 1;
        self.unlink(i);
        self.link(i, new);
    }

    /// The item with the smallest key and that key ((0, +inf) when every key
    /// is +inf). Moves the calendar forward over empty buckets.
    #[inline]
    pub(super) fn min(&mut self) -> (usize, f64) {
        let mut empty = 0;
        loop {
            let mut k = self.head[self.cur & self.mask];
            if k != NIL {
                let mut best = k as usize;
                let mut node = self.nodes[best];
                let mut best_key = node.key;
                while node.next != NIL {
                    k = node.next;
                    node = self.nodes[k as usize];
                    if node.key < best_key {
                        best = k as usize;
                        best_key = node.key;
                    }
                }
                return (best, best_key);
            }
            empty += 1;
            if empty > self.mask {
                // A whole year of empty buckets: everything is in the
                // overflow list. Restart the calendar at its earliest key.
                let mut earliest = f64::INFINITY;
                let mut k = self.head[self.overflow as usize];
                while k != NIL {
                    earliest = earliest.min(self.nodes[k as usize].key);
                    k = self.nodes[k as usize].next;
                }
                if earliest == f64::INFINITY {
                    return (0, f64::INFINITY);
                }
                self.origin = earliest;
                self.set_cur(0);
                self.pull_overflow();
                empty = 0;
                continue;
            }
            self.set_cur(self.cur + 1);
            if self.cur & self.mask == 0 {
                self.pull_overflow();
                empty = 0;
            }
        }
    }

    /// Moves the overflow items that now fall within the ring into it.
    #[cold]
    fn pull_overflow(&mut self) {
        let overflow = self.overflow;
        let mut k = self.head[overflow as usize];
        while k != NIL {
            let ku = k as usize;
            k = self.nodes[ku].next;
            let list = self.list_for(self.nodes[ku].key);
            if list != overflow {
                self.unlink(ku);
                self.link(ku, list);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::CalendarQueue;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// The reference: a linear scan for the smallest key.
    fn reference_min(keys: &[f64]) -> f64 {
        keys.iter().copied().fold(f64::INFINITY, f64::min)
    }

    fn check(q: &mut CalendarQueue, keys: &[f64]) {
        let (i, k) = q.min();
        let expected = reference_min(keys);
        assert_eq!(k, expected);
        if expected.is_finite() {
            assert_eq!(keys[i], k, "item {i} does not hold the minimum");
        }
        for (j, &kj) in keys.iter().enumerate() {
            assert_eq!(q.key(j), kj);
        }
    }

    /// Event-driven use: pop the minimum, give it a later key, and change a
    /// few other keys (ties, +inf, beyond the ring, below the current
    /// bucket), against the reference after every operation.
    #[test]
    fn calendar_matches_reference_under_random_operations() {
        for (seed, n, nb, width) in
            [(1u64, 50usize, 16usize, 0.1), (2, 200, 64, 0.01), (3, 7, 2, 5.0), (4, 300, 1024, 1.0)]
        {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let mut q = CalendarQueue::new(n, nb);
            let mut keys = vec![f64::INFINITY; n];
            check(&mut q, &keys);
            let mut now = 0.0;
            for round in 0..3 {
                q.reset(now, width);
                keys.fill(f64::INFINITY);
                for (i, key) in keys.iter_mut().enumerate() {
                    *key = if rng.random::<f64>() < 0.05 { f64::INFINITY } else { now + rng.random::<f64>() * 20.0 };
                    q.set(i, *key);
                }
                check(&mut q, &keys);
                for _ in 0..20_000 {
                    let (i, k) = q.min();
                    if k.is_finite() {
                        now = k;
                    }
                    let r: f64 = rng.random();
                    let new = match r {
                        r if r < 0.05 => f64::INFINITY,
                        r if r < 0.10 => now,
                        r if r < 0.15 => now + 1e3 * rng.random::<f64>(),
                        _ => now + rng.random::<f64>() * 3.0,
                    };
                    q.set(i, new);
                    keys[i] = new;
                    let j = rng.random_range(0..n);
                    let other = match rng.random::<f64>() {
                        r if r < 0.1 => now - rng.random::<f64>(),
                        r if r < 0.2 => keys[j],
                        r if r < 0.25 => f64::INFINITY,
                        _ => now + rng.random::<f64>() * 10.0,
                    };
                    q.set(j, other);
                    keys[j] = other;
                    let (_, k) = q.min();
                    assert_eq!(k, reference_min(&keys), "seed {seed} round {round}");
                }
                check(&mut q, &keys);
            }
        }
    }

    /// Same operations give the same answers, ties included.
    #[test]
    fn calendar_is_deterministic_with_ties() {
        let run = || {
            let mut q = CalendarQueue::new(10, 4);
            q.reset(0.0, 1.0);
            let mut out = Vec::new();
            for i in 0..10 {
                q.set(i, (i / 3) as f64);
            }
            for _ in 0..30 {
                let (i, k) = q.min();
                out.push((i, k));
                q.set(i, k + 2.0);
            }
            out
        };
        assert_eq!(run(), run());
    }
}

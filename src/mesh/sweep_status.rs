//! The sweep line's status: the polygon edges crossing the sweep line, in their order along it.
//!
//! A treap over edge ids (the arena is indexed by edge id, so a node is found in O(1) and removed
//! without a search), with parent links for neighbour steps. Priorities are a fixed hash of the
//! edge id, independent of the geometry, so the tree's depth is O(log n) in expectation whatever
//! the polygon. The order is never stored: insertion and point location take the caller's
//! comparison at the current sweep position (edges that do not cross keep their order while both
//! are in the status). Hand-written: `BTreeMap` needs a fixed `Ord` and gives no handle to
//! remove an element whose key can no longer be compared.

const NIL: u32 = u32::MAX;

#[derive(Clone, Copy)]
struct Node {
    left: u32,
    right: u32,
    parent: u32,
    prio: u32,
}

/// Ordered set of edge ids `0..capacity` with caller-supplied comparisons.
pub(crate) struct Status {
    nodes: Vec<Node>,
    root: u32,
}

/// A fixed pseudo-random priority for edge `e` (splitmix64 finaliser).
fn priority(e: u32) -> u32 {
    let mut z = (e as u64).wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    ((z ^ (z >> 31)) >> 32) as u32
}

impl Status {
    /// An empty status for edge ids below `capacity`.
    pub(crate) fn new(capacity: usize) -> Self {
        let nodes = (0..capacity as u32)
            .map(|e| Node { left: NIL, right: NIL, parent: NIL, prio: priority(e) })
            .collect();
        Status { nodes, root: NIL }
    }

    /// Inserts edge `x`; `goes_left(e)` says whether `x` lies before the present edge `e` (an
    /// error aborts the insertion and is returned, leaving `x` out).
    pub(crate) fn insert<E>(&mut self, x: u32, mut goes_left: impl FnMut(u32) -> Result<bool, E>) -> Result<(), E> {
        let xi = x as usize;
        self.nodes[xi].left = NIL;
        self.nodes[xi].right = NIL;
        if self.root == NIL {
            self.nodes[xi].parent = NIL;
            self.root = x;
            return Ok(());
        }
        let mut at = self.root;
        loop {
            let left = goes_left(at)?;
            let next = if left { self.nodes[at as usize].left } else { self.nodes[at as usize].right };
            if next == NIL {
                if left {
                    self.nodes[at as usize].left = x;
                } else {
                    self.nodes[at as usize].right = x;
                }
                self.nodes[xi].parent = at;
                break;
            }
            at = next;
        }
        while self.nodes[xi].parent != NIL && self.nodes[self.nodes[xi].parent as usize].prio < self.nodes[xi].prio {
            self.rotate_up(x);
        }
        Ok(())
    }

    /// Removes edge `x` (which must be present).
    pub(crate) fn remove(&mut self, x: u32) {
        loop {
            let Node { left, right, .. } = self.nodes[x as usize];
            let child = match (left, right) {
                (NIL, NIL) => break,
                (l, NIL) => l,
                (NIL, r) => r,
                (l, r) => {
                    if self.nodes[l as usize].prio > self.nodes[r as usize].prio {
                        l
                    } else {
                        r
                    }
                }
            };
            self.rotate_up(child);
        }
        let p = self.nodes[x as usize].parent;
        self.replace_child(p, x, NIL);
        self.nodes[x as usize].parent = NIL;
    }

    /// The edge before `x` in the order, if any.
    pub(crate) fn prev(&self, x: u32) -> Option<u32> {
        self.step(x, |n| n.left, |n| n.right)
    }

    /// The edge after `x` in the order, if any.
    pub(crate) fn next(&self, x: u32) -> Option<u32> {
        self.step(x, |n| n.right, |n| n.left)
    }

    /// The last edge `e` with `before(e)` true, for a predicate that is true on a prefix of the
    /// order (the edges left of a point); errors from the predicate are returned.
    pub(crate) fn last_where<E>(&self, mut before: impl FnMut(u32) -> Result<bool, E>) -> Result<Option<u32>, E> {
        let (mut at, mut found) = (self.root, None);
        while at != NIL {
            if before(at)? {
                found = Some(at);
                at = self.nodes[at as usize].right;
            } else {
                at = self.nodes[at as usize].left;
            }
        }
        Ok(found)
    }

    /// In-order neighbour of `x` on one side (`down` is that side's child, `up` the other's).
    fn step(&self, x: u32, down: impl Fn(&Node) -> u32, up: impl Fn(&Node) -> u32) -> Option<u32> {
        let mut c = down(&self.nodes[x as usize]);
        if c != NIL {
            loop {
                let u = up(&self.nodes[c as usize]);
                if u == NIL {
                    return Some(c);
                }
                c = u;
            }
        }
        let mut at = x;
        loop {
            let p = self.nodes[at as usize].parent;
            if p == NIL {
                return None;
            }
            if up(&self.nodes[p as usize]) == at {
                return Some(p);
            }
            at = p;
        }
    }

    /// Rotates `x` above its parent, keeping the in-order sequence.
    fn rotate_up(&mut self, x: u32) {
        let p = self.nodes[x as usize].parent;
        let g = self.nodes[p as usize].parent;
        if self.nodes[p as usize].left == x {
            let b = self.nodes[x as usize].right;
            self.nodes[p as usize].left = b;
            if b != NIL {
                self.nodes[b as usize].parent = p;
            }
            self.nodes[x as usize].right = p;
        } else {
            let b = self.nodes[x as usize].left;
            self.nodes[p as usize].right = b;
            if b != NIL {
                self.nodes[b as usize].parent = p;
            }
            self.nodes[x as usize].left = p;
        }
        self.nodes[p as usize].parent = x;
        self.nodes[x as usize].parent = g;
        self.replace_child(g, p, x);
    }

    /// Makes `new` the child of `parent` that `old` was (the root when `parent` is [`NIL`]);
    /// `new`'s own parent link is the caller's.
    fn replace_child(&mut self, parent: u32, old: u32, new: u32) {
        if parent == NIL {
            self.root = new;
        } else if self.nodes[parent as usize].left == old {
            self.nodes[parent as usize].left = new;
        } else {
            self.nodes[parent as usize].right = new;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Integers as keys: inserting, removing and stepping agree with a sorted Vec.
    #[test]
    fn matches_a_sorted_vec() {
        let n = 500u32;
        let key = |e: u32| (e as u64 * 7919) % 1009;
        let mut s = Status::new(n as usize);
        let mut v: Vec<u32> = Vec::new();
        for e in 0..n {
            s.insert::<()>(e, |o| Ok(key(e) < key(o))).unwrap();
            let at = v.partition_point(|&o| key(o) <= key(e));
            v.insert(at, e);
            if e % 3 == 2 {
                let r = v.remove((e as usize * 13) % v.len());
                s.remove(r);
            }
        }
        for (i, &e) in v.iter().enumerate() {
            assert_eq!(s.prev(e), if i == 0 { None } else { Some(v[i - 1]) });
            assert_eq!(s.next(e), v.get(i + 1).copied());
        }
        let probe = 500u64;
        let want = v.iter().rev().find(|&&e| key(e) < probe).copied();
        assert_eq!(s.last_where::<()>(|e| Ok(key(e) < probe)).unwrap(), want);
    }
}

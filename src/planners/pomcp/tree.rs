//! The POMCP search tree: history nodes (with their particles) and action nodes, in two
//! arenas indexed by `u32`.

use std::hash::{BuildHasher, Hash};

/// Marks a history node whose action children have not been created yet.
pub(super) const UNEXPANDED: u32 = u32::MAX;

/// A node for a history `h`: how often it was visited, where its action children start,
/// and the states that simulations reached it in (its particle belief).
#[derive(Clone, Debug)]
pub(super) struct HistoryNode<S> {
    pub visits: u64,
    /// Index of the first of this node's `num_actions` action nodes, or [`UNEXPANDED`].
    pub first_action: u32,
    pub particles: Vec<S>,
}

/// A node for `ha`: visit count, mean return, whether the prior allows it, and the
/// history nodes of the observations seen after it.
#[derive(Clone, Debug)]
pub(super) struct ActionNode<O> {
    pub visits: u64,
    pub value: f64,
    pub legal: bool,
    pub children: ObservationChildren<O>,
}

/// The history children of an action node, in the order they were first seen, each under
/// its observation. A lookup compares 64-bit hashes before observations: a search walks
/// about 25 children per lookup on the right-of-way model.
#[derive(Clone, Debug)]
pub(super) struct ObservationChildren<O> {
    keys: Vec<u64>,
    entries: Vec<(O, u32)>,
}

impl<O: PartialEq + Hash> ObservationChildren<O> {
    fn new() -> Self {
        ObservationChildren {
            keys: Vec::new(),
            entries: Vec::new(),
        }
    }

    fn key(observation: &O) -> u64 {
        rustc_hash::FxBuildHasher.hash_one(observation)
    }

    /// The history node seen after `observation`, or where a new one goes.
    pub fn find(&self, observation: &O) -> Result<u32, Vacant> {
        let key = Self::key(observation);
        self.keys
            .iter()
            .zip(&self.entries)
            .find(|(k, (o, _))| **k == key && o == observation)
            .map(|(_, (_, h))| *h)
            .ok_or(Vacant(key))
    }

    /// Records `history` as the node seen after `observation`, which [`Self::find`] did not
    /// find (its hash is not worked out again).
    pub fn insert(&mut self, at: Vacant, observation: O, history: u32) {
        self.keys.push(at.0);
        self.entries.push((observation, history));
    }

    /// The history node indices, for renumbering.
    fn histories_mut(&mut self) -> impl Iterator<Item = &mut u32> {
        self.entries.iter_mut().map(|(_, h)| h)
    }
}

/// An observation not among an action node's children: its hash, from the lookup that
/// missed it.
pub(super) struct Vacant(u64);

/// Both arenas; node 0 of `histories` is the root.
#[derive(Clone, Debug)]
pub(super) struct Tree<S, O> {
    pub histories: Vec<HistoryNode<S>>,
    pub actions: Vec<ActionNode<O>>,
    pub num_actions: usize,
}

impl<S: Clone, O: Clone + PartialEq + Hash> Tree<S, O> {
    /// A tree holding only an unexpanded root.
    pub fn new(num_actions: usize) -> Self {
        let mut t = Tree {
            histories: Vec::new(),
            actions: Vec::new(),
            num_actions,
        };
        t.clear();
        t
    }

    /// Drops every node but a fresh root.
    pub fn clear(&mut self) {
        self.histories.clear();
        self.actions.clear();
        self.histories.push(HistoryNode {
            visits: 0,
            first_action: UNEXPANDED,
            particles: Vec::new(),
        });
    }

    /// Total nodes in the tree.
    pub fn len(&self) -> usize {
        self.histories.len() + self.actions.len()
    }

    /// Adds an empty history node and returns its index.
    pub fn push_history(&mut self) -> u32 {
        self.histories.push(HistoryNode {
            visits: 0,
            first_action: UNEXPANDED,
            particles: Vec::new(),
        });
        (self.histories.len() - 1) as u32
    }

    /// Creates the action children of history `h` with their prior statistics.
    pub fn expand(&mut self, h: u32, priors: impl Iterator<Item = (bool, u64, f64)>) {
        let first = self.actions.len() as u32;
        for (legal, visits, value) in priors.take(self.num_actions) {
            self.actions.push(ActionNode {
                visits,
                value,
                legal,
                children: ObservationChildren::new(),
            });
        }
        self.histories[h as usize].first_action = first;
    }

    /// The history child of action node `an` for `observation`, or where a new one goes.
    pub fn child(&self, an: usize, observation: &O) -> Result<u32, Vacant> {
        self.actions[an].children.find(observation)
    }

    /// The history node reached from the root by `action` then `observation`.
    pub fn root_child(&self, action: usize, observation: &O) -> Option<u32> {
        let first = self.histories[0].first_action;
        if first == UNEXPANDED {
            return None;
        }
        self.child(first as usize + action, observation).ok()
    }

    /// Replaces the tree by the subtree under history node `new_root` (renumbered, with
    /// `new_root` as node 0).
    pub fn reroot(&mut self, new_root: u32) {
        let mut histories = Vec::new();
        let mut actions = Vec::new();
        // (old history index, new history index) pairs still to copy.
        let mut queue = vec![(new_root, 0u32)];
        histories.push(self.histories[new_root as usize].clone());
        while let Some((old, new)) = queue.pop() {
            let first = self.histories[old as usize].first_action;
            if first == UNEXPANDED {
                histories[new as usize].first_action = UNEXPANDED;
                continue;
            }
            let new_first = actions.len() as u32;
            histories[new as usize].first_action = new_first;
            for a in 0..self.num_actions {
                let mut node = self.actions[first as usize + a].clone();
                for child in node.children.histories_mut() {
                    let copied = histories.len() as u32;
                    histories.push(self.histories[*child as usize].clone());
                    queue.push((*child, copied));
                    *child = copied;
                }
                actions.push(node);
            }
        }
        self.histories = histories;
        self.actions = actions;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An observation whose hash is its value modulo 4: most keys collide, so a lookup
    /// must compare observations, not hashes only.
    #[derive(Clone, Debug, PartialEq)]
    struct Colliding(u32);

    impl Hash for Colliding {
        fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
            (self.0 % 4).hash(state);
        }
    }

    #[test]
    fn a_child_is_found_by_its_observation_in_the_order_first_seen() {
        let mut children = ObservationChildren::new();
        for o in 0..40 {
            let at = children.find(&Colliding(o)).expect_err("not there yet");
            children.insert(at, Colliding(o), 100 + o);
        }
        for o in 0..40 {
            assert_eq!(children.find(&Colliding(o)).ok(), Some(100 + o), "{o}");
        }
        assert!(children.find(&Colliding(40)).is_err());
        assert!(
            children.find(&Colliding(44)).is_err(),
            "same hash as 0, 4, ..., 36"
        );
        let order: Vec<u32> = children.histories_mut().map(|h| *h).collect();
        assert_eq!(order, (100..140).collect::<Vec<_>>());
    }

    /// Makes `history` action node `an`'s child for `observation`.
    fn add(t: &mut Tree<u8, char>, an: usize, observation: char, history: u32) {
        let at = t.child(an, &observation).expect_err("a new child");
        t.actions[an].children.insert(at, observation, history);
    }

    #[test]
    fn reroot_keeps_the_subtree_only() {
        let mut t: Tree<u8, char> = Tree::new(2);
        t.expand(0, std::iter::repeat((true, 0, 0.0)));
        let a = t.push_history();
        let b = t.push_history();
        add(&mut t, 0, 'x', a);
        add(&mut t, 1, 'y', b);
        t.histories[a as usize].particles.push(7);
        t.expand(a, std::iter::repeat((true, 3, 1.5)));
        let c = t.push_history();
        add(&mut t, 2, 'z', c);
        assert_eq!(t.root_child(0, &'x'), Some(a));
        t.reroot(a);
        assert_eq!(t.histories.len(), 2);
        assert_eq!(t.actions.len(), 2);
        assert_eq!(t.histories[0].particles, vec![7]);
        assert_eq!(t.actions[0].visits, 3);
        assert_eq!(t.root_child(0, &'z'), Some(1));
    }
}

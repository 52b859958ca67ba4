//! The DESPOT tree: belief nodes holding scenarios, action nodes holding rewards, and the
//! bounds the search keeps on both. It stores tree data only; the search is in `mod.rs`.
//!
//! Values are *weighted discounted* utilities, as in Ye et al. (2017): a node `b` at depth
//! `Δ` reached by `|Φ_b|` of the `K` scenarios carries `|Φ_b|/K · γ^Δ ·` (mean return of
//! its scenarios from there), so a parent's value is its reward plus the sum of its
//! children's. `l`/`mu` are the regularised bounds (a penalty `λ` per scenario and node of
//! the policy) the search optimises; `lower`/`upper` are the same without the penalty, for
//! reporting.

/// Marks a belief node whose action children have not been created.
pub(super) const UNEXPANDED: u32 = u32::MAX;

/// A belief node: the scenarios that reach it, with their current states.
#[derive(Clone, Debug)]
pub(super) struct BeliefNode<S> {
    pub scenarios: Vec<(u32, S)>,
    pub parent: u32,
    pub parent_action: u32,
    pub depth: usize,
    pub first_action: u32,
    /// Regularised default-policy lower bound `l0(b)`.
    pub l0: f64,
    /// Regularised lower bound `l(b)`.
    pub l: f64,
    /// Regularised upper bound `μ(b)`.
    pub mu: f64,
    /// Unregularised initial lower bound.
    pub lower0: f64,
    /// Unregularised lower bound.
    pub lower: f64,
    /// Unregularised upper bound.
    pub upper: f64,
}

/// An action node: its weighted reward and its observation children.
#[derive(Clone, Debug)]
pub(super) struct ActionNode {
    pub children: Vec<u32>,
    /// Weighted discounted reward minus the regularisation penalty.
    pub rho: f64,
    /// Weighted discounted reward.
    pub reward: f64,
    pub mu: f64,
    pub l: f64,
    pub lower: f64,
    pub upper: f64,
    /// Trials that chose this action.
    pub visits: u64,
}

/// The two arenas; belief node 0 is the root.
#[derive(Clone, Debug)]
pub(super) struct DespotTree<S> {
    pub beliefs: Vec<BeliefNode<S>>,
    pub actions: Vec<ActionNode>,
    pub num_actions: usize,
}

impl<S> DespotTree<S> {
    /// Total nodes.
    pub fn len(&self) -> usize {
        self.beliefs.len() + self.actions.len()
    }

    /// The action nodes of belief node `b` (empty if unexpanded).
    pub fn action_range(&self, b: u32) -> std::ops::Range<usize> {
        let first = self.beliefs[b as usize].first_action;
        if first == UNEXPANDED {
            0..0
        } else {
            first as usize..first as usize + self.num_actions
        }
    }

    /// Sets a node's bounds to its default-policy bound (a leaf that will not be refined).
    pub fn make_default(&mut self, b: u32) {
        let n = &mut self.beliefs[b as usize];
        n.mu = n.l0;
        n.l = n.l0;
        n.upper = n.lower0;
        n.lower = n.lower0;
    }

    /// Recomputes the bounds of every ancestor of `b` from their children, bottom up.
    pub fn backup(&mut self, mut b: u32) {
        while b != 0 {
            let parent = self.beliefs[b as usize].parent;
            let ba = self.beliefs[b as usize].parent_action as usize;
            self.refresh_action(ba);
            let node = &self.beliefs[parent as usize];
            let (mut mu, mut l, mut upper, mut lower) =
                (node.l0, node.l0, node.lower0, node.lower0);
            for a in self.action_range(parent) {
                let an = &self.actions[a];
                mu = mu.max(an.mu);
                l = l.max(an.l);
                upper = upper.max(an.upper);
                lower = lower.max(an.lower);
            }
            let node = &mut self.beliefs[parent as usize];
            node.mu = mu;
            node.l = l;
            node.upper = upper.max(lower);
            node.lower = lower;
            b = parent;
        }
    }

    /// Recomputes action node `ba`'s bounds from its children.
    pub fn refresh_action(&mut self, ba: usize) {
        let (mut mu, mut l, mut upper, mut lower) = (0.0, 0.0, 0.0, 0.0);
        for &c in &self.actions[ba].children {
            let n = &self.beliefs[c as usize];
            mu += n.mu;
            l += n.l;
            upper += n.upper;
            lower += n.lower;
        }
        let an = &mut self.actions[ba];
        an.mu = an.rho + mu;
        an.l = an.rho + l;
        an.upper = an.reward + upper;
        an.lower = an.reward + lower;
    }
}

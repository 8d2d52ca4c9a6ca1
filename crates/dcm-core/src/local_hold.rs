//! The local hold (`ControlParams::hold_local` with `commit_tree`): only the robots at the
//! ends of an uncertified tree link stop their task; the rest of the team keeps it.
//!
//! Proposition 1 of the paper keeps every tree link's h >= 0 while the model is right; what
//! it cannot cover is a link whose h turns negative because the model changed (new data near
//! the link). The team-wide hold (README, "What we changed", 9 and 12) stops everyone and
//! walks the whole team back. Here only the link's two ends do:
//!
//! - The joint configuration is recorded every `spacing` of the largest robot's travel in a
//!   ring with sequence numbers ([`History`]), whatever the certificate.
//! - A tree edge remembers the sequence number at which it entered the tree. With the
//!   committed tree (`commit_tree`), an edge enters only when it is certified, or while the
//!   whole team stands (the start), so every configuration of the pair (x_a, x_b) recorded
//!   since then was one where the edge was certified, or one it had before (a walk back), or
//!   the start.
//! - When the edge loses its certificate, its two ends walk back through the pair's own
//!   recorded configurations, newest first, until the model certifies it again; at the
//!   configuration where it entered (or the oldest one kept) they stand still. The truth is a
//!   function of the positions, so a pair configuration where the link was true is true
//!   again; the robots never move on the model's gradient where the model just changed its
//!   mind.
//! - A robot at the end of two uncertified edges cannot walk back two ways: it and the
//!   other ends of those edges stand still.
//!
//! The controls of these robots are fixed in the QP (`crate::step::fix_rows`): u = 0 for
//! robots standing still, the walk for walking ones, so no neighbour's row can drag them
//! (the held link has no row of its own); the neighbours' rows with them constrain the
//! neighbours alone. A walk that would break a row no other robot can restore (two walking
//! robots closing in on each other faster than the collision row allows, a walk into an
//! obstacle's margin) is slowed down, and below 1 mm/s that pair stands still. Nothing here allocates after [`LocalHold::new`].

use crate::Vec2;
use crate::graph::Edge;

/// No sequence number.
const NONE: u64 = u64::MAX;

/// A ring of joint configurations with increasing sequence numbers: the newest `capacity`
/// are kept.
#[derive(Debug, Clone)]
pub struct History {
    n: usize,
    cap: usize,
    buf: Vec<Vec2>,
    /// Sequence number of the next configuration recorded (the newest is `next - 1`).
    next: u64,
}

impl History {
    /// An empty history of `capacity` configurations of `n` robots (allocates).
    pub fn new(n: usize, capacity: usize) -> Self {
        let cap = capacity.max(2);
        Self {
            n,
            cap,
            buf: vec![Vec2::zeros(); n * cap],
            next: 0,
        }
    }

    /// Forgets every configuration.
    pub fn clear(&mut self) {
        self.next = 0;
    }

    /// Sequence number of the newest configuration (`None` when empty).
    pub fn newest(&self) -> Option<u64> {
        self.next.checked_sub(1)
    }

    /// Sequence number of the oldest configuration kept (`None` when empty).
    pub fn oldest(&self) -> Option<u64> {
        self.newest().map(|s| s.saturating_sub(self.cap as u64 - 1))
    }

    /// The configuration with sequence number `seq`, if it is still kept.
    pub fn get(&self, seq: u64) -> Option<&[Vec2]> {
        let (old, new) = (self.oldest()?, self.newest()?);
        if seq < old || seq > new {
            return None;
        }
        let slot = (seq % self.cap as u64) as usize;
        Some(&self.buf[slot * self.n..(slot + 1) * self.n])
    }

    /// Records `x` when some robot moved at least `spacing` from the newest configuration
    /// (always when empty); returns the newest sequence number afterwards.
    pub fn record(&mut self, x: &[Vec2], spacing: f64) -> Option<u64> {
        if x.len() != self.n {
            return self.newest();
        }
        if let Some(last) = self.newest().and_then(|s| self.get(s)) {
            let moved = x
                .iter()
                .zip(last)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            if moved < spacing {
                return self.newest();
            }
        }
        let slot = (self.next % self.cap as u64) as usize;
        self.buf[slot * self.n..(slot + 1) * self.n].copy_from_slice(x);
        self.next += 1;
        self.newest()
    }
}

/// What the local hold decided for one step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LocalHoldCounts {
    /// Uncertified tree edges.
    pub held_edges: usize,
    /// Robots standing still.
    pub frozen: usize,
    /// Robots walking back.
    pub walking: usize,
}

/// The local hold's state for one team (see the module docs).
#[derive(Debug, Clone)]
pub struct LocalHold {
    n: usize,
    history: History,
    /// `entered[a * n + b]` (a < b): sequence number at which the edge entered the tree.
    entered: Vec<u64>,
    /// `cursor[a * n + b]`: the recorded configuration the held edge walks back to.
    cursor: Vec<u64>,
    /// Edges of the last step's tree, as adjacency.
    in_tree: Vec<bool>,
    /// Number of uncertified tree edges at each robot this step.
    held_at: Vec<u8>,
    frozen: Vec<bool>,
    walking: Vec<bool>,
    /// The other end of a walking robot's held edge.
    partner: Vec<usize>,
    /// The walk of each walking robot (zero otherwise): its control, fixed in the QP.
    walk: Vec<Vec2>,
}

impl LocalHold {
    /// The state for `n` robots with a history of `capacity` configurations (allocates).
    pub fn new(n: usize, capacity: usize) -> Self {
        Self {
            n,
            history: History::new(n, capacity),
            entered: vec![NONE; n * n],
            cursor: vec![NONE; n * n],
            in_tree: vec![false; n * n],
            held_at: vec![0; n],
            frozen: vec![false; n],
            walking: vec![false; n],
            partner: vec![0; n],
            walk: vec![Vec2::zeros(); n],
        }
    }

    /// The fixed control of every robot that must not follow the QP's choice: `Some(0)` for
    /// a robot standing still, `Some(walk)` for a walking one, `None` for the others.
    pub fn fixed(&self, i: usize) -> Option<Vec2> {
        if self.frozen.get(i).copied().unwrap_or(false) {
            Some(Vec2::zeros())
        } else if self.walking.get(i).copied().unwrap_or(false) {
            Some(self.walk[i])
        } else {
            None
        }
    }

    /// Every walking robot stands still instead (the QP with the walks fixed had no usable
    /// solution; standing robots keep every safety row that holds now).
    pub fn stop_walks(&mut self) {
        for ((w, f), v) in self
            .walking
            .iter_mut()
            .zip(self.frozen.iter_mut())
            .zip(self.walk.iter_mut())
        {
            if *w {
                *w = false;
                *f = true;
                *v = Vec2::zeros();
            }
        }
    }

    /// Halves the walk of a walking robot and of the other end of its edge (so the pair
    /// still moves along its recorded configuration, only slower); below 1 mm/s both stand
    /// still. Used when their walk would break a row no control of the others can restore;
    /// at u = 0 such a row holds whenever it holds now (c = -gamma h <= 0), so repeated
    /// halving ends. Returns whether anything changed.
    pub fn slow_walk(&mut self, i: usize) -> bool {
        if !self.walking.get(i).copied().unwrap_or(false) {
            return false;
        }
        let p = self.partner[i];
        let stop = self.walk[i].norm().max(self.walk[p].norm()) < 2e-3;
        for r in [i, p] {
            if stop {
                self.walking[r] = false;
                self.frozen[r] = true;
                self.walk[r] = Vec2::zeros();
            } else {
                self.walk[r] *= 0.5;
            }
        }
        true
    }

    /// Forgets the history and every edge's memory (the team changed).
    pub fn clear(&mut self) {
        self.history.clear();
        self.entered.fill(NONE);
        self.cursor.fill(NONE);
        self.in_tree.fill(false);
    }

    /// Robots that must stand still this step (u = 0).
    pub fn frozen(&self) -> &[bool] {
        &self.frozen
    }

    /// Robots walking back this step.
    pub fn walking(&self) -> &[bool] {
        &self.walking
    }

    /// The recorded configurations.
    pub fn history(&self) -> &History {
        &self.history
    }

    /// One step: records `x`, updates every tree edge's memory, and writes the nominal
    /// controls to `nominal`: the task's `u_ref` for robots with only certified tree links,
    /// the walk back for the ends of an uncertified one, zero for robots standing still
    /// (see [`LocalHold::frozen`]). `tree_h[k]` is (h_ab, h_ba) of `tree[k]`. The walk
    /// approaches each recorded configuration at most at `speed` and `gain` (1/s) and takes
    /// the next older one within `reach` (m) of it. Slices of the wrong length leave
    /// `nominal` as `u_ref` with nothing held.
    #[allow(clippy::too_many_arguments)]
    pub fn plan(
        &mut self,
        x: &[Vec2],
        tree: &[Edge],
        tree_h: &[(f64, f64)],
        u_ref: &[Vec2],
        spacing: f64,
        reach: f64,
        speed: f64,
        gain: f64,
        nominal: &mut [Vec2],
    ) -> LocalHoldCounts {
        let n = self.n;
        self.frozen.fill(false);
        self.walking.fill(false);
        self.walk.fill(Vec2::zeros());
        self.held_at.fill(0);
        if x.len() != n || u_ref.len() != n || nominal.len() != n || tree.len() != tree_h.len() {
            nominal.iter_mut().zip(u_ref).for_each(|(v, r)| *v = *r);
            return LocalHoldCounts::default();
        }
        let now = self.history.record(x, spacing).unwrap_or(0);
        // Edges that left the tree forget their memory; new ones remember when they entered.
        self.in_tree.fill(false);
        for e in tree {
            self.in_tree[key(n, e)] = true;
        }
        for key in 0..n * n {
            if !self.in_tree[key] {
                self.entered[key] = NONE;
                self.cursor[key] = NONE;
            } else if self.entered[key] == NONE {
                self.entered[key] = now;
            }
        }
        let mut counts = LocalHoldCounts::default();
        for (e, &(hab, hba)) in tree.iter().zip(tree_h) {
            let key = key(n, e);
            if hab >= 0.0 && hba >= 0.0 {
                self.cursor[key] = NONE;
            } else {
                counts.held_edges += 1;
                self.held_at[e.a] = self.held_at[e.a].saturating_add(1);
                self.held_at[e.b] = self.held_at[e.b].saturating_add(1);
            }
        }
        nominal.copy_from_slice(u_ref);
        for (e, &(hab, hba)) in tree.iter().zip(tree_h) {
            if hab >= 0.0 && hba >= 0.0 {
                continue;
            }
            let key = key(n, e);
            let (a, b) = (e.a, e.b);
            if self.held_at[a] > 1 || self.held_at[b] > 1 {
                self.frozen[a] = true;
                self.frozen[b] = true;
                continue;
            }
            // Walk back from the configuration before this one, never past the entry.
            let floor = self.entered[key].max(self.history.oldest().unwrap_or(0));
            let mut c = if self.cursor[key] == NONE {
                now.saturating_sub(1).max(floor)
            } else {
                self.cursor[key].max(floor)
            };
            let mut target = None;
            while let Some(cfg) = self.history.get(c) {
                let (ta, tb) = (cfg[a], cfg[b]);
                let far = (ta - x[a]).norm().max((tb - x[b]).norm());
                if far >= reach {
                    target = Some((ta, tb, far));
                    break;
                }
                if c <= floor {
                    break;
                }
                c -= 1;
            }
            self.cursor[key] = c;
            match target {
                Some((ta, tb, far)) => {
                    let scale = (speed / far).min(gain);
                    nominal[a] = (ta - x[a]) * scale;
                    nominal[b] = (tb - x[b]) * scale;
                    self.walk[a] = nominal[a];
                    self.walk[b] = nominal[b];
                    self.walking[a] = true;
                    self.walking[b] = true;
                    self.partner[a] = b;
                    self.partner[b] = a;
                }
                None => {
                    self.frozen[a] = true;
                    self.frozen[b] = true;
                }
            }
        }
        for (((f, w), v), u) in self
            .frozen
            .iter()
            .zip(self.walking.iter_mut())
            .zip(self.walk.iter_mut())
            .zip(nominal.iter_mut())
        {
            if *f {
                *w = false;
                *v = Vec2::zeros();
                *u = Vec2::zeros();
                counts.frozen += 1;
            } else if *w {
                counts.walking += 1;
            }
        }
        counts
    }
}

fn key(n: usize, e: &Edge) -> usize {
    let (a, b) = if e.a < e.b { (e.a, e.b) } else { (e.b, e.a) };
    a * n + b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edge(a: usize, b: usize) -> Edge {
        Edge { a, b, w: 0.0 }
    }

    /// `plan` with a 1 cm spacing and reach, 0.2 m/s and gain 20 / s.
    fn plan(
        lh: &mut LocalHold,
        x: &[Vec2],
        tree: &[Edge],
        tree_h: &[(f64, f64)],
        u_ref: &[Vec2],
        nominal: &mut [Vec2],
    ) -> LocalHoldCounts {
        lh.plan(x, tree, tree_h, u_ref, 0.01, 0.01, 0.2, 20.0, nominal)
    }

    #[test]
    fn history_keeps_the_newest_configurations_by_sequence_number() {
        let mut h = History::new(1, 4);
        assert_eq!(h.newest(), None);
        assert_eq!(h.record(&[Vec2::new(0.0, 0.0)], 0.01), Some(0));
        assert_eq!(
            h.record(&[Vec2::new(0.005, 0.0)], 0.01),
            Some(0),
            "within spacing"
        );
        for k in 1..=6 {
            assert_eq!(h.record(&[Vec2::new(0.02 * k as f64, 0.0)], 0.01), Some(k));
        }
        assert_eq!(h.oldest(), Some(3));
        assert!(h.get(2).is_none(), "overwritten");
        assert!(h.get(7).is_none(), "not yet recorded");
        for k in 3..=6u64 {
            assert_eq!(h.get(k).map(|c| c[0].x), Some(0.02 * k as f64));
        }
        h.clear();
        assert_eq!(h.newest(), None);
    }

    /// Robots 0 and 1 (edge 0-1) and 2 (edge 1-2) move for 30 steps with every edge
    /// certified; then 0-1 loses its certificate. Oracle: the recorded path. Robots 0 and 1
    /// walk back through their own recorded pair configurations, newest first, robot 2 keeps
    /// its task, and at the configuration where 0-1 entered the tree the pair stands still.
    #[test]
    fn an_uncertified_pair_walks_back_its_own_path_and_stands_at_its_entry() {
        let n = 3;
        let (spacing, dt, speed) = (0.01, 0.05, 0.2);
        let certified = [(1.0, 1.0), (1.0, 1.0)];
        let mut lh = LocalHold::new(n, 256);
        let tree = [edge(0, 1), edge(1, 2)];
        let mut x = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(0.5, 0.0),
            Vec2::new(1.0, 0.0),
        ];
        let u_ref = vec![
            Vec2::new(0.0, 0.1),
            Vec2::new(0.1, 0.05),
            Vec2::new(-0.05, 0.1),
        ];
        let mut nominal = vec![Vec2::zeros(); n];
        let mut path = vec![];
        for _ in 0..30 {
            let c = plan(&mut lh, &x, &tree, &certified, &u_ref, &mut nominal);
            assert_eq!(c, LocalHoldCounts::default());
            assert_eq!(nominal, u_ref);
            path.push((x[0], x[1]));
            for (xi, ui) in x.iter_mut().zip(&nominal) {
                *xi += dt * ui;
            }
        }
        // 0-1 uncertified from now on: walk back.
        let held = [(-1.0, 0.5), (1.0, 1.0)];
        let mut visited = vec![false; path.len()];
        let mut steps = 0;
        loop {
            let c = plan(&mut lh, &x, &tree, &held, &u_ref, &mut nominal);
            assert_eq!(c.held_edges, 1);
            assert_eq!(nominal[2], u_ref[2], "robot 2 keeps its task");
            if c.frozen == 2 {
                assert!(lh.frozen()[0] && lh.frozen()[1] && !lh.frozen()[2]);
                assert_eq!(nominal[0], Vec2::zeros());
                assert_eq!(nominal[1], Vec2::zeros());
                break;
            }
            assert_eq!(c.walking, 2);
            for v in &nominal[..2] {
                assert!(v.norm() <= speed + 1e-12);
            }
            for (xi, ui) in x.iter_mut().zip(&nominal) {
                *xi += dt * ui;
            }
            for (k, (a, b)) in path.iter().enumerate() {
                if (a - x[0]).norm() <= spacing && (b - x[1]).norm() <= spacing {
                    visited[k] = true;
                }
            }
            steps += 1;
            assert!(steps < 200, "the walk ends");
        }
        // Every pair configuration of the path was revisited (within the reach), newest
        // first, and the pair stands at the one where the edge entered the tree (the first).
        assert!(visited.iter().all(|&v| v), "{visited:?}");
        assert!((x[0] - path[0].0).norm() <= spacing && (x[1] - path[0].1).norm() <= spacing);
        assert!(steps > 10, "{steps}");
        // Certified again: the task resumes and the memory is cleared.
        let c = plan(&mut lh, &x, &tree, &certified, &u_ref, &mut nominal);
        assert_eq!(c, LocalHoldCounts::default());
        assert_eq!(nominal, u_ref);
    }

    #[test]
    fn a_robot_between_two_uncertified_edges_stands_with_its_partners() {
        let n = 4;
        let mut lh = LocalHold::new(n, 16);
        let tree = [edge(0, 1), edge(1, 2), edge(2, 3)];
        let x = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(0.5, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.5, 0.0),
        ];
        let u_ref = vec![Vec2::new(0.1, 0.0); n];
        let mut nominal = vec![Vec2::zeros(); n];
        let held = [(-1.0, 1.0), (1.0, -0.2), (1.0, 1.0)];
        let c = plan(&mut lh, &x, &tree, &held, &u_ref, &mut nominal);
        assert_eq!(c.held_edges, 2);
        assert_eq!(lh.frozen(), &[true, true, true, false]);
        assert_eq!(c.frozen, 3);
        assert_eq!(nominal[3], u_ref[3]);
        assert!(nominal[..3].iter().all(|v| *v == Vec2::zeros()));
    }
}

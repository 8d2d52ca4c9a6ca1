//! A second link across every cut of the tree (`ControlParams::cut_backup`, with the local
//! hold): for each tree edge e, removing e splits the tree in two; a *backup* of e is a
//! certified non-tree edge between the two parts (its fundamental cycle in the tree passes
//! through e). The planner keeps the backups' CBF rows as well, so one tree link that turns
//! out false (a field that changes faster than the model follows) does not split the team:
//! the backup across the same cut is guarded too.
//!
//! [`CutCover::cover`] picks backups greedily in the candidates' order (the tree's weight
//! order: best first): a candidate is taken when its tree path holds an edge no backup taken
//! so far covers. Every tree edge that some candidate can cover ends up covered (a candidate
//! skipped only covers edges already covered). Nothing allocates after [`CutCover::new`].

use crate::graph::Edge;

/// No parent (a root).
const ROOT: usize = usize::MAX;

/// Scratch for choosing backups of a spanning tree (or forest) of `n` robots.
#[derive(Debug, Clone)]
pub struct CutCover {
    n: usize,
    /// Tree adjacency in CSR form.
    start: Vec<usize>,
    adj: Vec<(usize, usize)>,
    fill: Vec<usize>,
    parent: Vec<usize>,
    /// Index into the tree of the edge to the parent.
    parent_edge: Vec<usize>,
    depth: Vec<usize>,
    queue: Vec<usize>,
    covered: Vec<bool>,
}

impl CutCover {
    /// Scratch for `n` robots (allocates).
    pub fn new(n: usize) -> Self {
        Self {
            n,
            start: vec![0; n + 1],
            adj: vec![(0, 0); 2 * n],
            fill: vec![0; n],
            parent: vec![ROOT; n],
            parent_edge: vec![0; n],
            depth: vec![0; n],
            queue: Vec::with_capacity(n),
            covered: Vec::with_capacity(n),
        }
    }

    /// Chooses backups for the edges of `tree` from `candidates` (non-tree edges, best first)
    /// into `out` (cleared first). Edges with an end outside 0..n are ignored.
    pub fn cover(
        &mut self,
        tree: &[Edge],
        candidates: impl Iterator<Item = Edge>,
        out: &mut Vec<Edge>,
    ) {
        out.clear();
        let n = self.n;
        if tree.is_empty() || tree.len() >= n.max(1) {
            return;
        }
        // CSR adjacency of the tree.
        self.start.fill(0);
        for e in tree {
            if e.a >= n || e.b >= n {
                return;
            }
            self.start[e.a + 1] += 1;
            self.start[e.b + 1] += 1;
        }
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        self.fill.copy_from_slice(&self.start[..n]);
        for (k, e) in tree.iter().enumerate() {
            self.adj[self.fill[e.a]] = (e.b, k);
            self.fill[e.a] += 1;
            self.adj[self.fill[e.b]] = (e.a, k);
            self.fill[e.b] += 1;
        }
        // Parents and depths by BFS from every unvisited robot (a forest has several roots).
        self.parent.fill(ROOT);
        self.depth.fill(usize::MAX);
        for r in 0..n {
            if self.depth[r] != usize::MAX {
                continue;
            }
            self.depth[r] = 0;
            self.queue.clear();
            self.queue.push(r);
            let mut head = 0;
            while head < self.queue.len() {
                let v = self.queue[head];
                head += 1;
                for t in self.start[v]..self.start[v + 1] {
                    let (w, k) = self.adj[t];
                    if self.depth[w] == usize::MAX {
                        self.depth[w] = self.depth[v] + 1;
                        self.parent[w] = v;
                        self.parent_edge[w] = k;
                        self.queue.push(w);
                    }
                }
            }
        }
        self.covered.clear();
        self.covered.resize(tree.len(), false);
        let mut left = tree.len();
        for f in candidates {
            if left == 0 {
                break;
            }
            if f.a >= n || f.b >= n || f.a == f.b {
                continue;
            }
            if self.path_uncovered(f.a, f.b) == Some(true) {
                self.mark(f.a, f.b, &mut left);
                out.push(f);
            }
        }
    }

    /// Whether the tree path between a and b has an uncovered edge (`None`: a and b are in
    /// different trees of the forest).
    fn path_uncovered(&self, a: usize, b: usize) -> Option<bool> {
        let (mut a, mut b) = (a, b);
        let mut any = false;
        while a != b {
            if self.depth[a] < self.depth[b] {
                std::mem::swap(&mut a, &mut b);
            }
            if self.parent[a] == ROOT {
                return None;
            }
            any |= !self.covered[self.parent_edge[a]];
            a = self.parent[a];
        }
        Some(any)
    }

    fn mark(&mut self, a: usize, b: usize, left: &mut usize) {
        let (mut a, mut b) = (a, b);
        while a != b {
            if self.depth[a] < self.depth[b] {
                std::mem::swap(&mut a, &mut b);
            }
            let k = self.parent_edge[a];
            if !self.covered[k] {
                self.covered[k] = true;
                *left -= 1;
            }
            a = self.parent[a];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{UnionFind, minimum_spanning_tree};
    use rand::{Rng, SeedableRng};

    /// Brute force: are f's ends connected in the tree (forest), but not without edge k?
    fn reconnects(n: usize, tree: &[Edge], k: usize, f: &Edge) -> bool {
        let joined = |skip: Option<usize>| {
            let mut uf = UnionFind::default();
            uf.reset(n);
            for (t, e) in tree.iter().enumerate() {
                if Some(t) != skip {
                    uf.union(e.a, e.b);
                }
            }
            // union is false when the ends were already connected.
            !uf.union(f.a, f.b)
        };
        joined(None) && !joined(Some(k))
    }

    #[test]
    fn every_coverable_tree_edge_gets_a_backup_across_its_cut() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200 {
            let n = rng.random_range(2..14);
            let mut edges = vec![];
            for a in 0..n {
                for b in a + 1..n {
                    if rng.random_bool(0.4) {
                        edges.push(Edge {
                            a,
                            b,
                            w: rng.random_range(0.0..1.0),
                        });
                    }
                }
            }
            let mut uf = UnionFind::default();
            let mut tree = vec![];
            minimum_spanning_tree(n, &mut edges, &mut uf, &mut tree);
            let rest: Vec<Edge> = edges
                .iter()
                .filter(|e| !tree.iter().any(|t| (t.a, t.b) == (e.a, e.b)))
                .copied()
                .collect();
            let mut cc = CutCover::new(n);
            let mut out = vec![];
            cc.cover(&tree, rest.iter().copied(), &mut out);
            for k in 0..tree.len() {
                let coverable = rest.iter().any(|f| reconnects(n, &tree, k, f));
                let covered = out.iter().any(|f| reconnects(n, &tree, k, f));
                assert_eq!(
                    coverable, covered,
                    "tree edge {k} of {tree:?}, backups {out:?}"
                );
            }
            // No backup is redundant when it was taken: at most one per tree edge.
            assert!(out.len() <= tree.len());
        }
    }
}

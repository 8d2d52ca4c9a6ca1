//! Graph tools of Sec. III-C: the minimum spanning tree of the weighted strong-connectivity
//! graph (eq. graph_optimal) and the algebraic connectivity lambda_2 of a graph's Laplacian
//! (the metric of Fig. numerical).

/// An undirected weighted edge between robots `a < b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Smaller endpoint.
    pub a: usize,
    /// Larger endpoint.
    pub b: usize,
    /// Weight w_ab (eq. weight_gaussian).
    pub w: f64,
}

/// Disjoint-set forest with path halving and union by size; storage reused across calls.
#[derive(Debug, Clone, Default)]
pub struct UnionFind {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl UnionFind {
    /// Resets to `n` singletons (allocates only when `n` grows).
    pub fn reset(&mut self, n: usize) {
        self.parent.clear();
        self.parent.extend(0..n);
        self.size.clear();
        self.size.resize(n, 1);
    }

    /// Representative of `x`.
    pub fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    /// Joins the sets of `a` and `b`; false if they were already joined.
    pub fn union(&mut self, a: usize, b: usize) -> bool {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        if self.size[ra] < self.size[rb] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb] = ra;
        self.size[ra] += self.size[rb];
        true
    }
}

/// Kruskal's minimum spanning forest of `edges` over `n` vertices. Sorts `edges` in place
/// (ties broken by endpoints, so the result is deterministic) and writes the kept edges to
/// `tree`. Returns true when the forest spans all vertices (the graph is connected).
pub fn minimum_spanning_tree(
    n: usize,
    edges: &mut [Edge],
    uf: &mut UnionFind,
    tree: &mut Vec<Edge>,
) -> bool {
    edges.sort_unstable_by(|x, y| x.w.total_cmp(&y.w).then(x.a.cmp(&y.a)).then(x.b.cmp(&y.b)));
    uf.reset(n);
    tree.clear();
    for e in edges.iter() {
        if uf.union(e.a, e.b) {
            tree.push(*e);
            if tree.len() + 1 == n {
                break;
            }
        }
    }
    n <= 1 || tree.len() + 1 == n
}

/// True when the undirected graph with adjacency `adj` (row-major `n x n`, symmetric) is
/// connected.
pub fn is_connected(n: usize, adj: &[bool], uf: &mut UnionFind) -> bool {
    uf.reset(n);
    let mut comps = n;
    for i in 0..n {
        for j in i + 1..n {
            if adj[i * n + j] && uf.union(i, j) {
                comps -= 1;
            }
        }
    }
    comps <= 1
}

/// Second-smallest eigenvalue of the Laplacian L = D - A of the undirected graph `adj`
/// (row-major, symmetric, 0/1). lambda_2 > 0 iff the graph is connected. Allocates (metric,
/// not for the hard loop).
pub fn algebraic_connectivity(n: usize, adj: &[bool]) -> f64 {
    if n < 2 {
        return 0.0;
    }
    let mut l = nalgebra::DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            if i != j && adj[i * n + j] {
                l[(i, j)] = -1.0;
                l[(i, i)] += 1.0;
            }
        }
    }
    let mut ev: Vec<f64> = nalgebra::SymmetricEigen::new(l)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    ev.sort_by(f64::total_cmp);
    let l2 = ev[1];
    // Eigenvalues of a Laplacian are >= 0; clamp round-off around 0.
    if l2.abs() < 1e-9 { 0.0 } else { l2 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn adj_from(n: usize, edges: &[(usize, usize)]) -> Vec<bool> {
        let mut a = vec![false; n * n];
        for &(i, j) in edges {
            a[i * n + j] = true;
            a[j * n + i] = true;
        }
        a
    }

    #[test]
    fn lambda2_of_known_graphs() {
        // Path P_n: 2 - 2 cos(pi / n). Complete K_n: n. Disconnected: 0.
        for n in 2..8 {
            let path: Vec<_> = (0..n - 1).map(|i| (i, i + 1)).collect();
            let l2 = algebraic_connectivity(n, &adj_from(n, &path));
            let want = 2.0 - 2.0 * (std::f64::consts::PI / n as f64).cos();
            assert!((l2 - want).abs() < 1e-9, "path {n}: {l2} vs {want}");
            let mut all = vec![];
            for i in 0..n {
                for j in i + 1..n {
                    all.push((i, j));
                }
            }
            assert!((algebraic_connectivity(n, &adj_from(n, &all)) - n as f64).abs() < 1e-9);
        }
        let split = adj_from(4, &[(0, 1), (2, 3)]);
        assert_eq!(algebraic_connectivity(4, &split), 0.0);
        let mut uf = UnionFind::default();
        assert!(!is_connected(4, &split, &mut uf));
        assert!(is_connected(
            4,
            &adj_from(4, &[(0, 1), (1, 2), (2, 3)]),
            &mut uf
        ));
    }

    /// Brute force: the minimum weight over all (n-1)-subsets of edges that form a spanning tree.
    fn brute_force_mst(n: usize, edges: &[Edge]) -> Option<f64> {
        let m = edges.len();
        let mut best: Option<f64> = None;
        for mask in 0u32..(1 << m) {
            if mask.count_ones() as usize != n - 1 {
                continue;
            }
            let mut uf = UnionFind::default();
            uf.reset(n);
            let mut ok = true;
            let mut w = 0.0;
            for (k, e) in edges.iter().enumerate() {
                if mask & (1 << k) != 0 {
                    ok &= uf.union(e.a, e.b);
                    w += e.w;
                }
            }
            if ok {
                best = Some(best.map_or(w, |b: f64| b.min(w)));
            }
        }
        best
    }

    proptest! {
        #[test]
        fn mst_equals_brute_force(n in 2usize..6, seed in proptest::collection::vec((0usize..6, 0usize..6, -5.0f64..5.0), 1..12)) {
            let mut edges: Vec<Edge> = vec![];
            for (a, b, w) in seed {
                let (a, b) = (a % n, b % n);
                if a != b && !edges.iter().any(|e| e.a == a.min(b) && e.b == a.max(b)) {
                    edges.push(Edge { a: a.min(b), b: a.max(b), w });
                }
            }
            let want = brute_force_mst(n, &edges);
            let mut tree = vec![];
            let mut uf = UnionFind::default();
            let spans = minimum_spanning_tree(n, &mut edges, &mut uf, &mut tree);
            prop_assert_eq!(spans, want.is_some());
            if let Some(w) = want {
                let got: f64 = tree.iter().map(|e| e.w).sum();
                prop_assert!((got - w).abs() < 1e-9, "{} vs {}", got, w);
            }
        }
    }
}

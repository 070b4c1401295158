//! Nearest-node search for the RRT trees (paper §5: "the graph is searched for the node closest
//! to q_rand"), kept fast as the tree grows by a bucketed 2-d tree: points live in leaves of at
//! most [`LEAF`] points; a full leaf splits at the median of its wider axis; queries descend to
//! the query's leaf first and prune every subtree whose region is farther than the best distance
//! found so far.
//!
//! Ties are broken by the lower point index, so the answer never depends on the tree's shape
//! and the same seed always grows the same RRT.

use odoless_robot::nalgebra::Point2;
use std::cell::RefCell;

/// Points per leaf before it splits.
const LEAF: usize = 32;
const NONE: u32 = u32::MAX;

/// A node of the k-d tree: a split (`leaf == NONE`) or a leaf.
#[derive(Clone, Copy, Debug)]
struct Node {
    /// Split value on `axis`: points below it go to `child[0]`, the others to `child[1]`.
    split: f64,
    axis: u32,
    child: [u32; 2],
    /// Index into `leaves`, or `NONE` for a split node.
    leaf: u32,
}

/// The points of one leaf, with their indices.
#[derive(Clone, Debug, Default)]
struct Leaf {
    pts: Vec<[f64; 2]>,
    ids: Vec<u32>,
}

/// A set of points with nearest and within-radius queries.
#[derive(Clone, Debug)]
pub struct NearestIndex {
    points: Vec<[f64; 2]>,
    nodes: Vec<Node>,
    leaves: Vec<Leaf>,
    /// Reused search stack of `(node, squared distance bound)`.
    stack: RefCell<Vec<(u32, f64)>>,
}

impl NearestIndex {
    /// An empty index. The region is a hint only (kept for a stable API; any point works).
    pub fn new(_min: Point2<f64>, _max: Point2<f64>) -> Self {
        Self {
            points: Vec::new(),
            nodes: vec![Node {
                split: 0.0,
                axis: 0,
                child: [NONE, NONE],
                leaf: 0,
            }],
            leaves: vec![Leaf::default()],
            stack: RefCell::new(Vec::new()),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the index holds no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Adds a point; its index is the number of points added before it.
    pub fn insert(&mut self, p: Point2<f64>) {
        let id = self.points.len() as u32;
        let q = [p.x, p.y];
        self.points.push(q);
        let mut k = 0usize;
        while self.nodes[k].leaf == NONE {
            let n = self.nodes[k];
            k = n.child[usize::from(q[n.axis as usize] >= n.split)] as usize;
        }
        let l = self.nodes[k].leaf as usize;
        self.leaves[l].pts.push(q);
        self.leaves[l].ids.push(id);
        if self.leaves[l].pts.len() > LEAF {
            self.split_leaf(k);
        }
    }

    /// Splits the leaf of node `k` at the median of its wider axis (if its points differ).
    fn split_leaf(&mut self, k: usize) {
        let l = self.nodes[k].leaf as usize;
        let leaf = std::mem::take(&mut self.leaves[l]);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &leaf.pts {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let axis = usize::from(hi[1] - lo[1] > hi[0] - lo[0]);
        let mut vals: Vec<f64> = leaf.pts.iter().map(|p| p[axis]).collect();
        vals.sort_by(f64::total_cmp);
        let mut split = vals[vals.len() / 2];
        if split <= vals[0] {
            // Half or more sit at the minimum: split just above it instead.
            match vals.iter().find(|v| **v > vals[0]) {
                Some(v) => split = *v,
                None => {
                    self.leaves[l] = leaf; // all equal on the wider axis: identical points
                    return;
                }
            }
        }
        let mut below = Leaf::default();
        let mut above = Leaf::default();
        for (p, id) in leaf.pts.iter().zip(&leaf.ids) {
            let side = if p[axis] >= split {
                &mut above
            } else {
                &mut below
            };
            side.pts.push(*p);
            side.ids.push(*id);
        }
        self.leaves[l] = below;
        self.leaves.push(above);
        let below_node = self.nodes.len() as u32;
        self.nodes.push(Node {
            split: 0.0,
            axis: 0,
            child: [NONE, NONE],
            leaf: l as u32,
        });
        self.nodes.push(Node {
            split: 0.0,
            axis: 0,
            child: [NONE, NONE],
            leaf: (self.leaves.len() - 1) as u32,
        });
        self.nodes[k] = Node {
            split,
            axis: axis as u32,
            child: [below_node, below_node + 1],
            leaf: NONE,
        };
    }

    #[inline(always)]
    fn d2(p: [f64; 2], q: [f64; 2]) -> f64 {
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        dx * dx + dy * dy
    }

    /// The nearest point to `q` and its squared distance (lowest index on ties), or `None` when
    /// empty.
    pub fn nearest(&self, q: Point2<f64>) -> Option<(usize, f64)> {
        if self.points.is_empty() {
            return None;
        }
        let q = [q.x, q.y];
        let mut best = (u32::MAX, f64::INFINITY);
        let mut stack = self.stack.borrow_mut();
        stack.clear();
        stack.push((0, 0.0));
        while let Some((k, bound)) = stack.pop() {
            if bound > best.1 {
                continue;
            }
            let node = self.nodes[k as usize];
            if node.leaf != NONE {
                let leaf = &self.leaves[node.leaf as usize];
                for (p, &id) in leaf.pts.iter().zip(&leaf.ids) {
                    let d = Self::d2(*p, q);
                    if d < best.1 || (d == best.1 && id < best.0) {
                        best = (id, d);
                    }
                }
                continue;
            }
            let diff = q[node.axis as usize] - node.split;
            let [below, above] = node.child;
            let (near, far) = if diff >= 0.0 {
                (above, below)
            } else {
                (below, above)
            };
            // Push far first so near is explored first.
            if diff * diff <= best.1 {
                stack.push((far, bound.max(diff * diff)));
            }
            stack.push((near, bound));
        }
        Some((best.0 as usize, best.1))
    }

    /// Indices of every point within `radius` of `q` (inclusive), in increasing index order.
    pub fn within(&self, q: Point2<f64>, radius: f64, out: &mut Vec<usize>) {
        out.clear();
        let q = [q.x, q.y];
        let r2 = radius * radius;
        let mut stack: Vec<u32> = vec![0];
        while let Some(k) = stack.pop() {
            let node = self.nodes[k as usize];
            if node.leaf != NONE {
                let leaf = &self.leaves[node.leaf as usize];
                for (p, &id) in leaf.pts.iter().zip(&leaf.ids) {
                    if Self::d2(*p, q) <= r2 {
                        out.push(id as usize);
                    }
                }
                continue;
            }
            let diff = q[node.axis as usize] - node.split;
            if diff <= radius {
                stack.push(node.child[0]);
            }
            if diff >= -radius {
                stack.push(node.child[1]);
            }
        }
        out.sort_unstable();
    }

    /// The point with index `i`.
    pub fn point(&self, i: usize) -> Point2<f64> {
        Point2::new(self.points[i][0], self.points[i][1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_nearest(pts: &[Point2<f64>], q: Point2<f64>) -> (usize, f64) {
        let mut best = (0, f64::INFINITY);
        for (i, p) in pts.iter().enumerate() {
            let d = (p - q).norm_squared();
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn matches_brute_force(
            pts in proptest::collection::vec((-0.5..2.5f64, -0.5..1.5f64), 1..400),
            qs in proptest::collection::vec((-1.0..3.0f64, -1.0..2.0f64), 1..30),
            radius in 0.0..0.7f64,
        ) {
            let pts: Vec<Point2<f64>> = pts.into_iter().map(|(x, y)| Point2::new(x, y)).collect();
            let mut idx = NearestIndex::new(Point2::new(0.0, 0.0), Point2::new(2.0, 1.0));
            let mut out = Vec::new();
            for (n, p) in pts.iter().enumerate() {
                idx.insert(*p);
                if n % 37 != 0 && n + 1 != pts.len() {
                    continue;
                }
                for &(x, y) in &qs {
                    let q = Point2::new(x, y);
                    prop_assert_eq!(idx.nearest(q), Some(brute_nearest(&pts[..=n], q)));
                    idx.within(q, radius, &mut out);
                    let want: Vec<usize> = (0..=n).filter(|&i| (pts[i] - q).norm_squared() <= radius * radius).collect();
                    prop_assert_eq!(&out, &want);
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        /// Coarse integer coordinates: many ties and many equal split values.
        #[test]
        fn matches_brute_force_with_ties(
            pts in proptest::collection::vec((0i32..12, 0i32..12), 1..1500),
            qs in proptest::collection::vec((-2i32..14, -2i32..14), 1..20),
        ) {
            let pts: Vec<Point2<f64>> = pts.into_iter().map(|(x, y)| Point2::new(f64::from(x) * 0.5, f64::from(y) * 0.5)).collect();
            let mut idx = NearestIndex::new(Point2::new(0.0, 0.0), Point2::new(6.0, 6.0));
            let mut out = Vec::new();
            for p in &pts {
                idx.insert(*p);
            }
            for &(x, y) in &qs {
                let q = Point2::new(f64::from(x) * 0.5, f64::from(y) * 0.5);
                prop_assert_eq!(idx.nearest(q), Some(brute_nearest(&pts, q)));
                idx.within(q, 1.0, &mut out);
                let want: Vec<usize> = (0..pts.len()).filter(|&i| (pts[i] - q).norm_squared() <= 1.0).collect();
                prop_assert_eq!(&out, &want);
            }
        }
    }

    #[test]
    fn ties_go_to_the_lower_index() {
        let mut idx = NearestIndex::new(Point2::new(0.0, 0.0), Point2::new(1.0, 1.0));
        for _ in 0..200 {
            idx.insert(Point2::new(0.5, 0.5));
        }
        assert_eq!(idx.nearest(Point2::new(0.1, 0.1)).map(|n| n.0), Some(0));
        assert!(
            NearestIndex::new(Point2::new(0.0, 0.0), Point2::new(1.0, 1.0))
                .nearest(Point2::new(0.0, 0.0))
                .is_none()
        );
    }
}

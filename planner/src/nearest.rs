//! Nearest-node search for the RRT trees (paper §5: "the graph is searched for the node closest
//! to q_rand"), kept fast as the tree grows by an incremental 2-d tree: each inserted point
//! splits its leaf's region in x or y alternately, and queries prune every subtree whose region
//! is farther than the best distance found so far.
//!
//! Ties are broken by the lower point index, so the answer never depends on the tree's shape
//! and the same seed always grows the same RRT.

use odoless_robot::nalgebra::Point2;
use std::cell::RefCell;

/// Below this many points a linear scan is faster than the tree.
const LINEAR_BELOW: usize = 16;
const NONE: u32 = u32::MAX;

/// A set of points with nearest and within-radius queries.
#[derive(Clone, Debug, Default)]
pub struct NearestIndex {
    xy: Vec<[f64; 2]>,
    /// Reused search stack of `(node, squared distance bound)`.
    stack: RefCell<Vec<(u32, f64)>>,
    /// Children of each point's k-d node: `[below, above]` the split.
    child: Vec<[u32; 2]>,
    /// Split axis of each point's k-d node (0 = x, 1 = y).
    axis: Vec<u8>,
}

impl NearestIndex {
    /// An empty index. The region is a hint only (kept for a stable API; any point works).
    pub fn new(_min: Point2<f64>, _max: Point2<f64>) -> Self {
        Self::default()
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.xy.len()
    }

    /// Whether the index holds no point.
    pub fn is_empty(&self) -> bool {
        self.xy.is_empty()
    }

    /// Adds a point; its index is the number of points added before it.
    pub fn insert(&mut self, p: Point2<f64>) {
        let i = self.xy.len() as u32;
        let q = [p.x, p.y];
        self.xy.push(q);
        self.child.push([NONE, NONE]);
        if i == 0 {
            self.axis.push(0);
            return;
        }
        let mut k = 0u32;
        loop {
            let a = self.axis[k as usize] as usize;
            let side = usize::from(q[a] >= self.xy[k as usize][a]);
            let next = self.child[k as usize][side];
            if next == NONE {
                self.child[k as usize][side] = i;
                self.axis.push(1 - a as u8);
                return;
            }
            k = next;
        }
    }

    #[inline]
    fn d2(&self, i: usize, q: [f64; 2]) -> f64 {
        let p = self.xy[i];
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        dx * dx + dy * dy
    }

    /// The nearest point to `q` and its squared distance (lowest index on ties), or `None` when
    /// empty.
    pub fn nearest(&self, q: Point2<f64>) -> Option<(usize, f64)> {
        if self.xy.is_empty() {
            return None;
        }
        let q = [q.x, q.y];
        if self.xy.len() < LINEAR_BELOW {
            return Some(self.nearest_linear(q));
        }
        let mut best = (0u32, self.d2(0, q));
        let mut stack = self.stack.borrow_mut();
        stack.clear();
        stack.push((0, 0.0));
        while let Some((k, bound)) = stack.pop() {
            if bound > best.1 {
                continue;
            }
            let ku = k as usize;
            let d = self.d2(ku, q);
            if d < best.1 || (d == best.1 && k < best.0) {
                best = (k, d);
            }
            let a = self.axis[ku] as usize;
            let diff = q[a] - self.xy[ku][a];
            let [below, above] = self.child[ku];
            let (near, far) = if diff >= 0.0 {
                (above, below)
            } else {
                (below, above)
            };
            // Push far first so near is explored first.
            if far != NONE && diff * diff <= best.1 {
                stack.push((far, bound.max(diff * diff)));
            }
            if near != NONE {
                stack.push((near, bound));
            }
        }
        Some((best.0 as usize, best.1))
    }

    /// Brute-force scan (lowest index on ties).
    fn nearest_linear(&self, q: [f64; 2]) -> (usize, f64) {
        let mut best = (0usize, self.d2(0, q));
        for i in 1..self.xy.len() {
            let d = self.d2(i, q);
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }

    /// Indices of every point within `radius` of `q` (inclusive), in increasing index order.
    pub fn within(&self, q: Point2<f64>, radius: f64, out: &mut Vec<usize>) {
        out.clear();
        if self.xy.is_empty() {
            return;
        }
        let q = [q.x, q.y];
        let r2 = radius * radius;
        let mut stack: Vec<u32> = vec![0];
        while let Some(k) = stack.pop() {
            let ku = k as usize;
            if self.d2(ku, q) <= r2 {
                out.push(ku);
            }
            let a = self.axis[ku] as usize;
            let diff = q[a] - self.xy[ku][a];
            let [below, above] = self.child[ku];
            if below != NONE && diff <= radius {
                stack.push(below);
            }
            if above != NONE && diff >= -radius {
                stack.push(above);
            }
        }
        out.sort_unstable();
    }

    /// The point with index `i`.
    pub fn point(&self, i: usize) -> Point2<f64> {
        Point2::new(self.xy[i][0], self.xy[i][1])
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

//! The RRT graph of paper §5 (Fig. 8): nodes with one parent each, rooted at the start (or, for
//! RRT-Connect's second tree, at the goal).

use odoless_robot::nalgebra::Point2;

/// Marker for the root's parent.
pub const ROOT: u32 = u32::MAX;

/// A tree of points. Node 0 is the root.
#[derive(Clone, Debug, PartialEq)]
pub struct Tree {
    /// Node positions, world metres.
    pub nodes: Vec<Point2<f64>>,
    /// Parent index of each node ([`ROOT`] for node 0).
    pub parents: Vec<u32>,
}

impl Tree {
    /// A tree holding only its root.
    pub fn new(root: Point2<f64>) -> Self {
        Self {
            nodes: vec![root],
            parents: vec![ROOT],
        }
    }

    /// Adds `p` as a child of `parent`; returns its index.
    pub fn add(&mut self, p: Point2<f64>, parent: usize) -> usize {
        self.nodes.push(p);
        self.parents.push(parent as u32);
        self.nodes.len() - 1
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the tree is empty (never: the root is always there).
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The edges `(parent, child)` as point pairs, for pictures and tests.
    pub fn edges(&self) -> impl Iterator<Item = (Point2<f64>, Point2<f64>)> + '_ {
        self.parents
            .iter()
            .enumerate()
            .filter(|(_, p)| **p != ROOT)
            .map(|(i, p)| (self.nodes[*p as usize], self.nodes[i]))
    }

    /// The points from the root to node `i`, inclusive.
    pub fn path_from_root(&self, i: usize) -> Vec<Point2<f64>> {
        let mut out = Vec::new();
        let mut k = i as u32;
        while k != ROOT && out.len() <= self.nodes.len() {
            out.push(self.nodes[k as usize]);
            k = self.parents[k as usize];
        }
        out.reverse();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_from_root_follows_parents() {
        let mut t = Tree::new(Point2::new(0.0, 0.0));
        let a = t.add(Point2::new(1.0, 0.0), 0);
        let _b = t.add(Point2::new(0.0, 1.0), 0);
        let c = t.add(Point2::new(2.0, 0.0), a);
        assert_eq!(
            t.path_from_root(c),
            vec![
                Point2::new(0.0, 0.0),
                Point2::new(1.0, 0.0),
                Point2::new(2.0, 0.0)
            ]
        );
        assert_eq!(t.edges().count(), 3);
    }
}

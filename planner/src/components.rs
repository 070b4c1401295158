//! Connected regions of free cells, for the fast "unreachable goal" answer (beyond the paper).
//!
//! Regions are **4-connected**. That is exact for the planner's edge check: an edge that passes
//! from one cell to a diagonal neighbour goes through their shared corner, where the supercover
//! walk also visits the two other cells, so a valid path can only move between 4-neighbours.
//! Start and goal in different regions therefore means no valid path exists at all.

/// A label per cell (row-major): 0 for blocked cells, 1.. for the free region the cell is in.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Components {
    labels: Vec<u32>,
    count: u32,
    free_cells: usize,
}

impl Components {
    /// Labels the free cells of a `width × height` grid; `blocked(i)` says whether row-major cell
    /// `i` is blocked.
    pub fn label(width: usize, height: usize, blocked: impl Fn(usize) -> bool) -> Self {
        let n = width * height;
        let mut labels = vec![0u32; n];
        let mut seen = vec![false; n];
        let mut count = 0u32;
        let mut free_cells = 0usize;
        let mut stack = Vec::new();
        for seed in 0..n {
            if seen[seed] || blocked(seed) {
                continue;
            }
            count += 1;
            seen[seed] = true;
            stack.push(seed);
            while let Some(i) = stack.pop() {
                labels[i] = count;
                free_cells += 1;
                let (c, r) = (i % width, i / width);
                let mut push = |j: usize| {
                    if !seen[j] && !blocked(j) {
                        seen[j] = true;
                        stack.push(j);
                    }
                };
                if c > 0 {
                    push(i - 1);
                }
                if c + 1 < width {
                    push(i + 1);
                }
                if r > 0 {
                    push(i - width);
                }
                if r + 1 < height {
                    push(i + width);
                }
            }
        }
        Self {
            labels,
            count,
            free_cells,
        }
    }

    /// The region label of row-major cell `i` (0 if blocked or out of range).
    pub fn label_of(&self, i: usize) -> u32 {
        self.labels.get(i).copied().unwrap_or(0)
    }

    /// Number of free regions.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Number of free cells.
    pub fn free_cells(&self) -> usize {
        self.free_cells
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_neighbours_are_separate_regions() {
        // . #
        // # .
        let blocked = [false, true, true, false];
        let comp = Components::label(2, 2, |i| blocked[i]);
        assert_eq!(comp.count(), 2);
        assert_ne!(comp.label_of(0), comp.label_of(3));
        assert_eq!(comp.label_of(1), 0);
        assert_eq!(comp.free_cells(), 2);
    }

    #[test]
    fn a_wall_splits_and_a_gap_joins() {
        let (w, h) = (5, 3);
        let wall = |i: usize| i % w == 2;
        let split = Components::label(w, h, wall);
        assert_eq!(split.count(), 2);
        let gap = Components::label(w, h, |i| wall(i) && i / w != 1);
        assert_eq!(gap.count(), 1);
        assert_eq!(gap.label_of(0), gap.label_of(w * h - 1));
    }
}

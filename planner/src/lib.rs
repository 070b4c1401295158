//! Obstacle detection (occupancy matrix, safety zone; paper §4) and RRT path planning (paper §5).

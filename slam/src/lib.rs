//! Odometry-free SLAM from a scanning laser alone (paper §3). Depends on `odoless-robot` only.

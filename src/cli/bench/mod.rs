//! Benchmarks, run as `odoless bench …`: each prints side-by-side figures from one run, as
//! medians (the machine is shared and noisy), and one JSON object with `--json`.

pub mod buildings;
pub mod closed_loop;
pub mod matcher;
pub mod planner;
pub mod sim;

/// Median and 90th percentile of a sample (sorted in place); zeros for an empty sample.
pub fn median_p90(xs: &mut [f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (0.0, 0.0);
    }
    xs.sort_by(f64::total_cmp);
    let at = |q: f64| xs[((xs.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.9))
}

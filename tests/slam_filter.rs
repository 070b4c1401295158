//! Issue 3: the Data_valid filter (paper §3) on the paper arena at the simulator's default
//! noise, judged by the simulator's per-beam labels along the survey route: it must remove at
//! least 95 % of the mixed pixels and at most 2 % of the clean points.

use odoless::cli::bench::matcher::record_scenario_survey;
use odoless_sim::BeamLabel;
use odoless_slam::{BeamClass, SlamParams, classify};
use std::path::Path;

#[test]
fn filter_removes_mixed_pixels_and_keeps_clean_points() {
    let rec = record_scenario_survey(Path::new("scenarios/paper-arena.toml"), None).expect("sim");
    let params = SlamParams::default();
    let (mut mixed, mut mixed_removed) = (0usize, 0usize);
    let (mut clean, mut clean_removed, mut clean_as_mixed) = (0usize, 0usize, 0usize);
    let (mut noisy, mut noisy_removed) = (0usize, 0usize);
    for (scan, truth) in rec.scans.iter().zip(&rec.truth) {
        let classes = classify(scan, &rec.spec, &params);
        for (class, label) in classes.iter().zip(&truth.labels) {
            let removed = *class != BeamClass::Valid;
            match label {
                BeamLabel::MixedPixel => {
                    mixed += 1;
                    mixed_removed += usize::from(removed);
                }
                BeamLabel::Clean => {
                    clean += 1;
                    clean_removed += usize::from(removed);
                    clean_as_mixed += usize::from(*class == BeamClass::MixedPixel);
                }
                BeamLabel::Noisy => {
                    noisy += 1;
                    noisy_removed += usize::from(removed);
                }
                _ => {}
            }
        }
    }
    let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
    println!(
        "{} scans: mixed pixels removed {}/{} = {:.2} %; clean points removed {}/{} = {:.3} % \
         ({} as mixed pixels); noisy (oblique) points removed {}/{} = {:.2} %",
        rec.scans.len(),
        mixed_removed,
        mixed,
        pct(mixed_removed, mixed),
        clean_removed,
        clean,
        pct(clean_removed, clean),
        clean_as_mixed,
        noisy_removed,
        noisy,
        pct(noisy_removed, noisy)
    );
    assert!(mixed > 100, "too few mixed pixels to judge: {mixed}");
    assert!(pct(mixed_removed, mixed) >= 95.0);
    assert!(pct(clean_removed, clean) <= 2.0);
}

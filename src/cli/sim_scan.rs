//! `odoless sim scan`: one simulated scan from the scenario's start pose, as CSV and PNG (the
//! simulator without the algorithms).

use crate::picture::{Canvas, Figure, Swatch, colour};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Laser, Scan};
use odoless_sim::{BeamLabel, Sim};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Arguments of `odoless sim scan`.
#[derive(clap::Args, Debug)]
pub struct ScanArgs {
    /// Scenario file (TOML), e.g. scenarios/paper-arena.toml.
    pub scenario: PathBuf,
    /// Output folder for scan.csv and scan.png (created if missing).
    #[arg(long, default_value = "out/scan")]
    pub out: PathBuf,
    /// Seed of the noise; default: the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// Takes one scan at the start pose and writes `scan.csv` and `scan.png`.
pub fn run(args: &ScanArgs) -> anyhow::Result<()> {
    let (scenario, mut sim) = crate::scenario::load_sim(&args.scenario, args.seed)?;
    crate::output::prepare_dir(&args.out, &["scan.csv", "scan.png"])?;
    let scan = sim.next_scan()?;
    let csv = args.out.join("scan.csv");
    crate::output::write(&csv, scan_csv(&sim, &scan))?;
    let png = args.out.join("scan.png");
    crate::output::save_picture(&scan_picture(&sim, &scan, &scenario.name), &png)?;
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for l in &sim.last_truth().labels {
        *counts.entry(l.as_str()).or_default() += 1;
    }
    outln!(
        "{}: one scan of {} steps from {} at t = {:.3} s",
        scenario.name,
        scan.ranges_mm.len(),
        sim.last_truth().pose_at_start(),
        scan.stamp_s
    )?;
    let summary: Vec<String> = counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
    outln!("beams: {}", summary.join(", "))?;
    outln!("wrote {} and {}", csv.display(), png.display())?;
    Ok(())
}

/// The scan as CSV: `step,angle_rad,range_mm,label,true_range_mm`.
pub fn scan_csv(sim: &Sim, scan: &Scan) -> String {
    let spec = sim.spec();
    let truth = sim.last_truth();
    let mut out = String::from("step,angle_rad,range_mm,label,true_range_mm\n");
    for (i, r) in scan.ranges_mm.iter().enumerate() {
        let step = scan.step(i);
        let _ = writeln!(
            out,
            "{step},{:.6},{r},{},{}",
            spec.angle_rad(step),
            truth.labels[i].as_str(),
            truth.true_ranges_mm[i]
        );
    }
    out
}

/// The arena (walls and objects), the scan points (mixed pixels apart) placed with the true
/// pose of each beam, and the robot; titled with the scenario and the beam counts.
pub fn scan_picture(sim: &Sim, scan: &Scan, name: &str) -> Figure {
    let arena = &sim.config().world.arena;
    let t = arena.wall_thickness_m;
    let min = Point2::new(-t - 0.05, -t - 0.05);
    let max = Point2::new(arena.width_m + t + 0.05, arena.height_m + t + 0.05);
    let mut canvas = Canvas::fit(min, max, 900);
    draw_world(&mut canvas, sim, min, max);
    let spec = sim.spec().clone();
    let truth = sim.last_truth();
    let (mut hits, mut mixed) = (0, 0);
    for (i, r) in scan.ranges_mm.iter().enumerate() {
        if *r < spec.dmin_mm {
            continue;
        }
        let step = scan.step(i);
        let pose = truth.pose_at(scan.step_stamp_s(&spec, step));
        let a = spec.angle_rad(step);
        let r_m = f64::from(*r) / 1000.0;
        let p = pose.transform_point(&Point2::new(r_m * a.cos(), r_m * a.sin()));
        let c = if truth.labels[i] == BeamLabel::MixedPixel {
            mixed += 1;
            colour::FLAGGED
        } else {
            hits += 1;
            colour::SCAN
        };
        canvas.dot(p, 1, c);
    }
    let pose = truth.pose_at_start();
    canvas.footprint(&pose, sim.config().robot.footprint_m, colour::ROBOT);
    let mut f = Figure::new(canvas, format!("one scan of {name}"));
    f.subtitle = format!(
        "{} steps at t = {:.3} s from ({:.2}, {:.2}) m, {:.0}° · {hits} points, {mixed} mixed pixels",
        scan.ranges_mm.len(),
        scan.stamp_s,
        pose.x(),
        pose.y(),
        pose.theta().to_degrees()
    );
    f.legend = vec![
        (
            Swatch::Fill(colour::WORLD),
            "walls and objects (the world)".into(),
        ),
        (Swatch::Dot(colour::SCAN), "scan points".into()),
        (Swatch::Dot(colour::FLAGGED), "mixed pixels".into()),
        (
            Swatch::Outline(colour::ROBOT),
            "robot footprint (line: heading)".into(),
        ),
    ];
    f
}

/// Fills every pixel whose centre lies inside a wall or an object.
pub fn draw_world(canvas: &mut Canvas, sim: &Sim, min: Point2<f64>, max: Point2<f64>) {
    let dark = colour::WORLD;
    let step = 1.0 / canvas.px_per_m();
    let mut y = min.y + 0.5 * step;
    while y < max.y {
        let mut x = min.x + 0.5 * step;
        while x < max.x {
            if sim.obstacle_at([x, y]) {
                canvas.dot(Point2::new(x, y), 0, dark);
            }
            x += step;
        }
        y += step;
    }
}

//! `odoless sim calibrate`: the simulated laser's error model beside real recordings, every
//! figure measured the same way on both sides.
//!
//! What it measures on each scan (no truth needed, so real and simulated scans go through the
//! same code):
//! - **Wall spread**: the scan is cut into runs of beams on one surface (consecutive ranges
//!   closer than `CONTINUITY`), the runs are split into straight pieces (Douglas–Peucker), and
//!   each piece of at least [`MIN_WALL_BEAMS`] beams gets a total-least-squares line; σ is the
//!   RMS of the residuals without the two beams at each end (where edges blend). A surface that
//!   is not flat inflates σ, so on real data it is an upper bound of the range noise.
//! - **Mixed pixels at depth jumps**: two surfaces (runs of ≥ 3 beams) at most 3 beams apart
//!   whose facing ends differ by more than [`JUMP_M`]; the jump holds a mixed pixel when a beam
//!   between them lies between the two ranges, off both by more than `MIXED_MARGIN`.
//! - **Dropouts** (error codes): on a surface (1–2 error beams between two ends of one surface,
//!   per beam on a surface), at a jump (an error code between the two sides of a depth jump,
//!   per jump), and long gaps (runs of ≥ 3 error beams: nothing in range, glass, black).
//! - **Intensity** (`ME` scans only): on the wall pieces, ln I against ln cos θ within each
//!   piece (where the range changes with the incidence as r = d / cos θ, so the slope is p + q
//!   of I ∝ r^−p cos^q θ), ln I against ln r on the returns near normal incidence (cos θ > 0.9)
//!   pooled over pieces (which assumes those surfaces reflect alike: one scan cannot tell a
//!   darker surface from a farther one), and the beam-to-beam noise from second differences.
//!
//! Real sources: the recorded UTM-30LX session (one `ME` scan), the BreezySLAM URG-04LX log and
//! four CARMEN SICK logs (the Infinite Corridor log is left out: its ranges are rounded to 5 cm).

use crate::logs::{ReadOptions, read_log};
use crate::scenario::Scenario;
use anyhow::Context;
use odoless_robot::{Laser, LaserSpec, Scan};
use odoless_sim::Sim;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `odoless sim calibrate`.
#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// Scenario the simulated scans are taken in (from its start pose, standing).
    #[arg(default_value = "scenarios/calibration/utm-room.toml")]
    pub scenario: PathBuf,
    /// Folder of the real recordings (`scip/`, `breezyslam/`, `carmen/`).
    #[arg(long, default_value = "../shared/data")]
    pub data: PathBuf,
    /// Simulated scans to measure.
    #[arg(long, default_value_t = 20)]
    pub scans: usize,
    /// Seed of the simulated noise; default: the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the figures as JSON (one object) instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Range bins of the wall spread, m (lower edges; the last is open).
pub const RANGE_BINS_M: [f64; 5] = [0.3, 1.0, 2.0, 4.0, 8.0];
/// Fewest beams of a wall piece.
pub const MIN_WALL_BEAMS: usize = 12;
/// Smallest depth jump, m.
pub const JUMP_M: f64 = 0.3;

/// Two consecutive ranges lie on one surface when they differ by less than this, m.
fn continuity_m(r_m: f64) -> f64 {
    0.03 + 0.03 * r_m
}

/// Largest distance of a point from its wall piece's chord before the piece is split, m.
fn split_m(r_m: f64) -> f64 {
    0.03 + 0.01 * r_m
}

/// A beam between two surfaces is a mixed pixel when off both by more than this, m.
fn mixed_margin_m(r_m: f64) -> f64 {
    0.05f64.max(0.02 * r_m)
}

/// The spread along walls in one range bin.
#[derive(Clone, Debug, Default, Serialize)]
pub struct WallBin {
    /// Lower edge of the bin, m.
    pub from_m: f64,
    /// Wall pieces whose mean range fell in the bin.
    pub pieces: usize,
    /// Median over the pieces of σ of the residuals to their line, mm.
    pub median_sigma_mm: Option<f64>,
    /// Smallest and largest σ of a piece, mm.
    pub sigma_range_mm: Option<[f64; 2]>,
}

/// The intensity model fitted to a source's `ME` scans: I = I₁ · r^−p · cos^q θ · (1 + σ·z).
#[derive(Clone, Debug, Serialize)]
pub struct IntensityFit {
    /// Returns used (on wall pieces, outliers dropped).
    pub returns: usize,
    /// Of those, near normal incidence (cos θ > 0.9).
    pub normal_returns: usize,
    /// I at 1 m, normal incidence (from the normal-incidence returns).
    pub at_1m: f64,
    /// p (from the normal-incidence returns across surfaces).
    pub range_exponent: f64,
    /// p + q (within each wall piece).
    pub within_wall_slope: f64,
    /// q = (p + q) − p.
    pub incidence_exponent: f64,
    /// Relative beam-to-beam noise σ.
    pub noise: f64,
    /// Spread of the pieces' mean ln I about the fit (the surfaces' reflectivities), as a
    /// factor: e^σ.
    pub surface_spread: f64,
}

/// Everything measured on one source.
#[derive(Clone, Debug, Serialize)]
pub struct LaserStats {
    /// Where the scans come from.
    pub source: String,
    /// Scans measured.
    pub scans: usize,
    /// Beams in them.
    pub beams: usize,
    /// Wall spread per range bin.
    pub walls: Vec<WallBin>,
    /// Depth jumps found.
    pub jumps: usize,
    /// Of those, with a mixed pixel between the two sides.
    pub mixed_jumps: usize,
    /// Of those, with an error code between the two sides.
    pub edge_dropouts: usize,
    /// Beams on surfaces (the runs of ≥ 3 beams).
    pub surface_beams: usize,
    /// Error beams inside a surface (1–2 between two ends that continue each other).
    pub surface_dropouts: usize,
    /// Beams with an error code.
    pub error_beams: usize,
    /// Beams in runs of ≥ 3 error codes.
    pub long_gap_beams: usize,
    /// The intensity fit, for scans with intensities.
    pub intensity: Option<IntensityFit>,
}

/// The 95 % Wilson score interval of a share of `k` in `n`.
pub fn wilson_95(k: usize, n: usize) -> Option<[f64; 2]> {
    if n == 0 {
        return None;
    }
    let (k, n, z) = (k as f64, n as f64, 1.96f64);
    let p = k / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    let lo = if k == 0.0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if k == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    Some([lo, hi])
}

/// A share's count and total, for its interval.
type Counts = fn(&LaserStats) -> (usize, usize);

fn ratio(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// One beam as the statistics see it.
#[derive(Clone, Copy)]
struct Beam {
    range_m: f64,
    angle_rad: f64,
    intensity: Option<f64>,
}

impl Beam {
    fn xy(&self) -> [f64; 2] {
        [
            self.range_m * self.angle_rad.cos(),
            self.range_m * self.angle_rad.sin(),
        ]
    }
}

/// A straight wall piece: its beams and its line's normal.
struct Piece {
    beams: Vec<Beam>,
    normal: [f64; 2],
}

/// Accumulates the statistics of scans of one source.
struct Collector {
    stats: LaserStats,
    sigmas: Vec<Vec<f64>>,
    pieces: Vec<Piece>,
}

impl Collector {
    fn new(source: &str) -> Self {
        Self {
            stats: LaserStats {
                source: source.to_string(),
                scans: 0,
                beams: 0,
                walls: Vec::new(),
                jumps: 0,
                mixed_jumps: 0,
                edge_dropouts: 0,
                surface_beams: 0,
                surface_dropouts: 0,
                error_beams: 0,
                long_gap_beams: 0,
                intensity: None,
            },
            sigmas: vec![Vec::new(); RANGE_BINS_M.len()],
            pieces: Vec::new(),
        }
    }

    fn add(&mut self, scan: &Scan, spec: &LaserSpec) {
        let beams: Vec<Option<Beam>> = (0..scan.ranges_mm.len())
            .map(|i| {
                let r = scan.ranges_mm[i];
                (r >= spec.dmin_mm).then(|| Beam {
                    range_m: f64::from(r) / 1000.0,
                    angle_rad: spec.angle_rad(scan.step(i)),
                    intensity: scan
                        .intensities
                        .as_ref()
                        .and_then(|v| v.get(i))
                        .map(|v| f64::from(*v)),
                })
            })
            .collect();
        let s = &mut self.stats;
        s.scans += 1;
        s.beams += beams.len();
        s.error_beams += beams.iter().filter(|b| b.is_none()).count();
        // Error runs of 3 or more.
        let mut run = 0;
        for b in &beams {
            if b.is_none() {
                run += 1;
            } else {
                if run >= 3 {
                    s.long_gap_beams += run;
                }
                run = 0;
            }
        }
        if run >= 3 {
            s.long_gap_beams += run;
        }
        // Runs of beams on one surface: (first index, last index).
        let mut runs: Vec<(usize, usize)> = Vec::new();
        for (i, b) in beams.iter().enumerate() {
            let Some(b) = b else { continue };
            let continues = i > 0
                && beams[i - 1]
                    .is_some_and(|a| (a.range_m - b.range_m).abs() < continuity_m(b.range_m));
            match runs.last_mut() {
                Some(last) if continues => last.1 = i,
                _ => runs.push((i, i)),
            }
        }
        let surfaces: Vec<(usize, usize)> =
            runs.iter().copied().filter(|(a, b)| b - a >= 2).collect();
        s.surface_beams += surfaces.iter().map(|(a, b)| b - a + 1).sum::<usize>();
        for pair in surfaces.windows(2) {
            let (end, start) = (pair[0].1, pair[1].0);
            if start - end - 1 > 3 {
                continue;
            }
            let (Some(a), Some(b)) = (beams[end], beams[start]) else {
                continue;
            };
            let between = &beams[end + 1..start];
            let errors = between.iter().filter(|x| x.is_none()).count();
            let (lo, hi) = (a.range_m.min(b.range_m), a.range_m.max(b.range_m));
            if hi - lo > JUMP_M {
                s.jumps += 1;
                s.edge_dropouts += usize::from(errors > 0);
                let mixed = between.iter().flatten().any(|m| {
                    let margin = mixed_margin_m(m.range_m);
                    m.range_m > lo + margin && m.range_m < hi - margin
                });
                s.mixed_jumps += usize::from(mixed);
            } else if errors == between.len()
                && errors <= 2
                && hi - lo < continuity_m(hi) * (errors + 1) as f64
            {
                s.surface_dropouts += errors;
            }
        }
        for (a, b) in &surfaces {
            let run: Vec<Beam> = beams[*a..=*b].iter().flatten().copied().collect();
            split_walls(&run, &mut self.pieces, &mut self.sigmas);
        }
    }

    fn finish(mut self) -> LaserStats {
        self.stats.walls = RANGE_BINS_M
            .iter()
            .zip(self.sigmas)
            .map(|(from, v)| WallBin {
                from_m: *from,
                pieces: v.len(),
                sigma_range_mm: (!v.is_empty()).then(|| {
                    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    [lo * 1000.0, hi * 1000.0]
                }),
                median_sigma_mm: median(v).map(|m| m * 1000.0),
            })
            .collect();
        self.stats.intensity = fit_intensity(&self.pieces);
        self.stats
    }
}

/// Splits a run of beams on one surface into straight pieces (Douglas–Peucker on the chord),
/// keeping those of at least [`MIN_WALL_BEAMS`] beams, their σ binned by mean range.
fn split_walls(run: &[Beam], pieces: &mut Vec<Piece>, sigmas: &mut [Vec<f64>]) {
    if run.len() < MIN_WALL_BEAMS {
        return;
    }
    let (p, q) = (run[0].xy(), run[run.len() - 1].xy());
    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
    let len = dx.hypot(dy).max(1e-9);
    let far = run
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let x = b.xy();
            (i, ((x[0] - p[0]) * dy - (x[1] - p[1]) * dx).abs() / len)
        })
        .max_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((k, d)) = far
        && d > split_m(run[k].range_m)
        && k > 0
        && k + 1 < run.len()
    {
        split_walls(&run[..=k], pieces, sigmas);
        split_walls(&run[k..], pieces, sigmas);
        return;
    }
    // Without the two beams at each end, where edges blend.
    let inner = &run[2..run.len() - 2];
    let Some((normal, sigma_m)) = fit_line(inner) else {
        return;
    };
    let mean_range_m = inner.iter().map(|b| b.range_m).sum::<f64>() / inner.len() as f64;
    let bin = RANGE_BINS_M.iter().rposition(|from| mean_range_m >= *from);
    if let Some(bin) = bin {
        sigmas[bin].push(sigma_m);
        pieces.push(Piece {
            beams: inner.to_vec(),
            normal,
        });
    }
}

/// Total-least-squares line through the beams' points: its unit normal and the RMS of the
/// residuals (with n − 2 degrees of freedom).
fn fit_line(beams: &[Beam]) -> Option<([f64; 2], f64)> {
    let n = beams.len();
    if n < 3 {
        return None;
    }
    let pts: Vec<[f64; 2]> = beams.iter().map(Beam::xy).collect();
    let mx = pts.iter().map(|p| p[0]).sum::<f64>() / n as f64;
    let my = pts.iter().map(|p| p[1]).sum::<f64>() / n as f64;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (x, y) = (p[0] - mx, p[1] - my);
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let normal = [-th.sin(), th.cos()];
    let ss: f64 = pts
        .iter()
        .map(|p| ((p[0] - mx) * normal[0] + (p[1] - my) * normal[1]).powi(2))
        .sum();
    Some((normal, (ss / (n - 2) as f64).sqrt()))
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Slope and intercept of the least-squares line y = a + b·x.
fn regress(xy: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = xy.len() as f64;
    let mx = xy.iter().map(|p| p.0).sum::<f64>() / n;
    let my = xy.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 1e-12).then(|| (my - sxy / sxx * mx, sxy / sxx))
}

/// The intensity fit over the wall pieces (see the module docs); `None` without intensities.
fn fit_intensity(pieces: &[Piece]) -> Option<IntensityFit> {
    // Per piece: (ln r, ln cos θ, ln I) of the returns within a factor 2.5 of its median.
    let per_piece: Vec<Vec<(f64, f64, f64)>> = pieces
        .iter()
        .filter_map(|p| {
            let med = median(p.beams.iter().filter_map(|b| b.intensity).collect())?;
            Some(
                p.beams
                    .iter()
                    .filter_map(|b| {
                        let i = b.intensity.filter(|i| *i > med / 2.5 && *i < med * 2.5)?;
                        let cos = (b.angle_rad.cos() * p.normal[0]
                            + b.angle_rad.sin() * p.normal[1])
                            .abs();
                        Some((b.range_m.ln(), cos.max(1e-3).ln(), i.ln()))
                    })
                    .collect(),
            )
        })
        .filter(|v: &Vec<_>| v.len() >= 3)
        .collect();
    if per_piece.is_empty() {
        return None;
    }
    // Within pieces: ln I against ln cos θ about each piece's means.
    let centred: Vec<(f64, f64)> = per_piece
        .iter()
        .flat_map(|v| {
            let n = v.len() as f64;
            let (mc, mi) = (
                v.iter().map(|x| x.1).sum::<f64>() / n,
                v.iter().map(|x| x.2).sum::<f64>() / n,
            );
            v.iter().map(move |x| (x.1 - mc, x.2 - mi))
        })
        .collect();
    let within = regress(&centred).map_or(0.0, |(_, b)| b);
    let normal: Vec<(f64, f64)> = per_piece
        .iter()
        .flatten()
        .filter(|x| x.1 > 0.9f64.ln())
        .map(|x| (x.0, x.2))
        .collect();
    let (ln_at_1m, slope) = regress(&normal)?;
    let p = -slope;
    // The surfaces: each piece's mean ln I against the fitted model at its mean r and cos θ.
    let offsets: Vec<f64> = per_piece
        .iter()
        .map(|v| {
            let n = v.len() as f64;
            v.iter()
                .map(|x| x.2 - (ln_at_1m - p * x.0 + (within - p) * x.1))
                .sum::<f64>()
                / n
        })
        .collect();
    let mo = offsets.iter().sum::<f64>() / offsets.len() as f64;
    let spread = (offsets.iter().map(|o| (o - mo).powi(2)).sum::<f64>() / offsets.len() as f64)
        .sqrt()
        .exp();
    // Beam-to-beam noise: robust σ of I_k / mean(I_k−1, I_k+1) − 1, over √1.5.
    let mut second: Vec<f64> = Vec::new();
    for piece in pieces {
        let v: Vec<f64> = piece.beams.iter().filter_map(|b| b.intensity).collect();
        second.extend(v.windows(3).map(|w| w[1] / (0.5 * (w[0] + w[2])) - 1.0));
    }
    let m = median(second.clone()).unwrap_or(0.0);
    let mad = median(second.iter().map(|x| (x - m).abs()).collect()).unwrap_or(0.0);
    Some(IntensityFit {
        returns: per_piece.iter().map(Vec::len).sum(),
        normal_returns: normal.len(),
        at_1m: ln_at_1m.exp(),
        range_exponent: p,
        within_wall_slope: within,
        incidence_exponent: within - p,
        noise: 1.4826 * mad / 1.5f64.sqrt(),
        surface_spread: spread,
    })
}

/// Measures the scans of one source.
pub fn measure(source: &str, spec: &LaserSpec, scans: &[Scan]) -> LaserStats {
    let mut c = Collector::new(source);
    for s in scans {
        c.add(s, spec);
    }
    c.finish()
}

/// The `ME` scan of the recorded real UTM-30LX session (`scip/example_utm_30lx.logr`).
pub fn real_utm_scan(data: &Path) -> anyhow::Result<(LaserSpec, Scan)> {
    use odoless_hw::recording::{parse_log, stream};
    use odoless_hw::scip::{Framer, Reply, ScanKind};
    let path = data.join("scip/example_utm_30lx.logr");
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let records = parse_log(&bytes).with_context(|| path.display().to_string())?;
    let mut framer = Framer::new();
    framer.push(&stream(&records));
    let spec = LaserSpec::utm_30lx();
    while let Some(reply) = framer.next_reply() {
        let reply = reply.with_context(|| path.display().to_string())?;
        if !reply.starts_with(b"ME") || !reply.windows(4).any(|w| w == b"\n99b") {
            continue;
        }
        let data = Reply::parse(&reply)
            .and_then(|r| r.scan(ScanKind::WithIntensity, spec.step_count()))
            .with_context(|| format!("{}: the ME reply", path.display()))?;
        let scan = Scan {
            stamp_s: f64::from(data.timestamp_ms) / 1000.0,
            first_step: spec.amin,
            ranges_mm: data.ranges_mm,
            intensities: data.intensities,
        };
        return Ok((spec, scan));
    }
    anyhow::bail!("{}: no ME scan in the recording", path.display())
}

/// The real sources under `data`: (name, spec, scans).
pub fn real_sources(data: &Path) -> anyhow::Result<Vec<(String, LaserSpec, Vec<Scan>)>> {
    let (spec, scan) = real_utm_scan(data)?;
    let mut out = vec![("UTM-30LX (real, 1 ME scan)".to_string(), spec, vec![scan])];
    let logs = [
        (
            "URG-04LX house (BreezySLAM exp1)",
            "breezyslam/exp1.dat",
            50.0,
        ),
        ("SICK ACES (CARMEN)", "carmen/aces-corrected.log.gz", 50.0),
        (
            "SICK Freiburg 101",
            "carmen/freiburg-101-corrected.log.gz",
            81.0,
        ),
        ("SICK Intel lab", "carmen/intel-corrected.log.gz", 81.0),
        ("SICK Seattle", "carmen/seattle-corrected.log.gz", 81.0),
    ];
    for (name, file, no_return_m) in logs {
        let options = ReadOptions {
            carmen_no_return_m: no_return_m,
            ..ReadOptions::default()
        };
        let log = read_log(&data.join(file), &options)?;
        let scans = log.records.into_iter().map(|r| r.scan).collect();
        out.push((name.to_string(), log.spec, scans));
    }
    Ok(out)
}

/// `scans` simulated scans from the scenario's start pose, the robot standing.
pub fn simulated_scans(
    scenario: &Path,
    seed: Option<u64>,
    scans: usize,
) -> anyhow::Result<(LaserSpec, Vec<Scan>)> {
    let s = Scenario::from_file(scenario)?;
    let mut sim = Sim::new(&s.sim_config(), seed.unwrap_or(s.seed))
        .with_context(|| format!("{}: cannot build the simulation", scenario.display()))?;
    let spec = sim.spec().clone();
    let scans = (0..scans)
        .map(|_| sim.next_scan())
        .collect::<Result<Vec<_>, _>>()?;
    Ok((spec, scans))
}

/// Every source measured: the real ones, then the simulation.
#[derive(Clone, Debug, Serialize)]
pub struct Calibration {
    /// The real recordings.
    pub real: Vec<LaserStats>,
    /// The simulated UTM-30LX.
    pub sim: LaserStats,
}

/// Measures everything `args` names.
pub fn calibrate(args: &CalibrateArgs) -> anyhow::Result<Calibration> {
    let real = real_sources(&args.data)?
        .iter()
        .map(|(name, spec, scans)| measure(name, spec, scans))
        .collect();
    let (spec, scans) = simulated_scans(&args.scenario, args.seed, args.scans)?;
    let sim = measure(
        &format!("sim UTM-30LX ({} scans)", scans.len()),
        &spec,
        &scans,
    );
    Ok(Calibration { real, sim })
}

/// One row of the table: a measure's value per source, the UTM-30LX scan's own range of it,
/// and how it is printed (scaled, with so many digits).
type Row = (String, Vec<Option<f64>>, Option<[f64; 2]>, f64, usize);

fn fmt_opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("—".to_string(), |x| format!("{:.*}", digits, x * scale))
}

/// Whether `sim` lies within the real values' range: "yes", "no (below)", "no (above)", or
/// "—" when neither side has a value.
fn verdict(real: &[Option<f64>], sim: Option<f64>) -> String {
    let r: Vec<f64> = real.iter().flatten().copied().collect();
    let (Some(s), false) = (sim, r.is_empty()) else {
        return "—".into();
    };
    let lo = r.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if s < lo {
        "no (below)".into()
    } else if s > hi {
        "no (above)".into()
    } else {
        "yes".into()
    }
}

impl Calibration {
    /// The table: one row per measure, one column per source, the simulation last, then
    /// whether it lies within the real sources' range.
    pub fn table(&self) -> String {
        let all: Vec<&LaserStats> = self.real.iter().chain(std::iter::once(&self.sim)).collect();
        let mut rows: Vec<Row> = Vec::new();
        let utm = &self.real[0];
        for (k, from) in RANGE_BINS_M.iter().enumerate() {
            let to = RANGE_BINS_M
                .get(k + 1)
                .map_or("∞".to_string(), |t| format!("{t}"));
            rows.push((
                format!("wall σ, mm, {from}–{to} m"),
                all.iter().map(|s| s.walls[k].median_sigma_mm).collect(),
                utm.walls[k].sigma_range_mm,
                1.0,
                1,
            ));
        }
        // Shares: (name, its count and total, scale, digits).
        let shares: [(&str, Counts, f64, usize); 5] = [
            (
                "mixed pixels per depth jump, %",
                |s| (s.mixed_jumps, s.jumps),
                100.0,
                1,
            ),
            (
                "dropouts on surfaces, ‰ of beams",
                |s| (s.surface_dropouts, s.surface_beams),
                1000.0,
                2,
            ),
            (
                "jumps with a dropout at the edge, %",
                |s| (s.edge_dropouts, s.jumps),
                100.0,
                1,
            ),
            (
                "error codes, % of beams",
                |s| (s.error_beams, s.beams),
                100.0,
                1,
            ),
            (
                "in runs of ≥ 3 error codes, % of beams",
                |s| (s.long_gap_beams, s.beams),
                100.0,
                1,
            ),
        ];
        for (name, counts, scale, digits) in shares {
            let (k, n) = counts(utm);
            rows.push((
                name.to_string(),
                all.iter()
                    .map(|s| {
                        let (k, n) = counts(s);
                        ratio(k, n)
                    })
                    .collect(),
                wilson_95(k, n),
                scale,
                digits,
            ));
        }
        let mut out = String::new();
        let header: Vec<String> = all.iter().map(|s| s.source.clone()).collect();
        out.push_str(&format!(
            "| measure | {} | sim within the real range | the UTM-30LX scan's own range¹ | sim within it |\n",
            header.join(" | ")
        ));
        out.push_str(&format!("|---|{}---|---|---|\n", "---|".repeat(all.len())));
        for (name, values, own, scale, digits) in &rows {
            let cells: Vec<String> = values
                .iter()
                .map(|v| fmt_opt(*v, *scale, *digits))
                .collect();
            let (real, sim) = values.split_at(values.len() - 1);
            let own_text = own.map_or("—".to_string(), |[lo, hi]| {
                format!("{:.*}–{:.*}", *digits, lo * scale, *digits, hi * scale)
            });
            let own_verdict = own.map_or("—".to_string(), |[lo, hi]| {
                verdict(
                    &[Some(lo * scale), Some(hi * scale)],
                    sim[0].map(|v| v * scale),
                )
            });
            out.push_str(&format!(
                "| {name} | {} | {} | {own_text} | {own_verdict} |\n",
                cells.join(" | "),
                verdict(real, sim[0]),
            ));
        }
        let counts: Vec<String> = all
            .iter()
            .map(|s| {
                let pieces: usize = s.walls.iter().map(|w| w.pieces).sum();
                format!("{} scans, {pieces} walls, {} jumps", s.scans, s.jumps)
            })
            .collect();
        out.push_str(&format!("| measured on | {} | | | |\n", counts.join(" | ")));
        out.push_str(
            "\n¹ wall σ: the smallest and largest σ of its wall pieces in the bin; shares: the 95 % \
             Wilson interval of its counts (one scan: wide).\n",
        );
        out
    }

    /// The intensity fits side by side (sources with intensities only).
    pub fn intensity_table(&self) -> String {
        let fits: Vec<(&str, &IntensityFit)> = self
            .real
            .iter()
            .chain(std::iter::once(&self.sim))
            .filter_map(|s| s.intensity.as_ref().map(|f| (s.source.as_str(), f)))
            .collect();
        let mut out = String::new();
        let names: Vec<&str> = fits.iter().map(|f| f.0).collect();
        out.push_str(&format!("| intensity | {} |\n", names.join(" | ")));
        out.push_str(&format!("|---|{}\n", "---|".repeat(fits.len())));
        type Field = fn(&IntensityFit) -> String;
        let fields: [(&str, Field); 7] = [
            ("returns used (near normal incidence)", |f| {
                format!("{} ({})", f.returns, f.normal_returns)
            }),
            ("I at 1 m, normal incidence", |f| format!("{:.0}", f.at_1m)),
            ("range exponent p (I ∝ r^−p)", |f| {
                format!("{:.3}", f.range_exponent)
            }),
            ("within-wall slope on ln cos θ (p + q)", |f| {
                format!("{:.3}", f.within_wall_slope)
            }),
            ("incidence exponent q (I ∝ cos^q θ)", |f| {
                format!("{:.3}", f.incidence_exponent)
            }),
            ("beam-to-beam noise σ, %", |f| {
                format!("{:.2}", 100.0 * f.noise)
            }),
            ("surfaces' spread about the fit, ×", |f| {
                format!("{:.2}", f.surface_spread)
            }),
        ];
        for (name, f) in fields {
            let cells: Vec<String> = fits.iter().map(|(_, fit)| f(fit)).collect();
            out.push_str(&format!("| {name} | {} |\n", cells.join(" | ")));
        }
        out
    }
}

/// `odoless sim calibrate`.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let c = calibrate(args)?;
    if args.json {
        outln!("{}", serde_json::to_string(&c)?)?;
        return Ok(());
    }
    outln!("The laser's errors, real recordings beside the simulated UTM-30LX's defaults")?;
    outln!("(scenario {}):", args.scenario.display())?;
    outln!()?;
    out!("{}", c.table())?;
    outln!()?;
    out!("{}", c.intensity_table())?;
    Ok(())
}

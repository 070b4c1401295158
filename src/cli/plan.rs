//! `odoless plan`: plan once on a map (a PGM, or a ROS `map.yaml` such as `odoless run` writes)
//! and draw it as the paper's Figs. 15–16 — obstacles
//! black, safety zone gray, the RRT tree in thin lines, the raw path thin, the smoothed path
//! thick blue, start and goal marked — into `DIR/plan.png`, with the effective parameters and
//! the paths in `DIR/plan.json`.

use crate::picture::{Bounds, Canvas, Figure, Swatch, colour};
use anyhow::{Context, bail};
use odoless_planner::pgm::sidecar_path;
use odoless_planner::{
    CellClass, Occupancy, Plan, Planner, PlannerParams, load_any_map, load_map, path_length,
    search, smooth_result,
};
use odoless_robot::nalgebra::{Point2, Vector2};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `odoless plan`.
#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    /// The map: a binary PGM (dark = blocked, origin at 0, 0), with an optional JSON sidecar
    /// (resolution, start, goal) beside it; or a ROS map.yaml (image, resolution, origin,
    /// negate, thresholds), which places the map in world coordinates as `run` wrote it.
    pub map: PathBuf,
    /// Start `X,Y`, metres (default: the sidecar's).
    #[arg(long, value_parser = parse_xy, allow_hyphen_values = true)]
    pub start: Option<[f64; 2]>,
    /// Goal `X,Y`, metres (default: the sidecar's).
    #[arg(long, value_parser = parse_xy, allow_hyphen_values = true)]
    pub goal: Option<[f64; 2]>,
    /// Planner: rrt (the paper's), rrt_connect or rrt_star.
    #[arg(long, default_value = "rrt")]
    pub planner: String,
    /// Seed of the planner's random generator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Iteration limit (the library default is the paper's 500, enough for 2 m maps only).
    #[arg(long, default_value_t = 20_000)]
    pub max_iterations: u32,
    /// Planning budget, ms: what the query's collision checks may cost, counted in the cells
    /// they visit (deterministic: the same on every machine); the iteration limit stays the
    /// backstop. Default: none.
    #[arg(long)]
    pub budget_ms: Option<f64>,
    /// Inflate the map's dark cells by this safety-zone radius, metres (for a raw, uninflated
    /// map). Without it the map is taken as already inflated.
    #[arg(long)]
    pub inflate_m: Option<f64>,
    /// Output folder.
    #[arg(long, default_value = "out/plan")]
    pub out: PathBuf,
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y] = parts.as_slice() else {
        return Err(format!("expected X,Y in metres, got {s:?}"));
    };
    let num = |v: &str| {
        v.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{v:?} is not a finite number"))
    };
    Ok([num(x)?, num(y)?])
}

#[derive(Serialize)]
struct Summary<'a> {
    map: String,
    start: [f64; 2],
    goal: [f64; 2],
    inflate_m: Option<f64>,
    params: &'a PlannerParams,
    iterations: u32,
    budget_used_ms: f64,
    tree_nodes: usize,
    escaped_to: Option<[f64; 2]>,
    raw_length_m: f64,
    smoothed_length_m: f64,
    raw: Vec<[f64; 2]>,
    smoothed: Vec<[f64; 2]>,
}

fn xy(p: &Point2<f64>) -> [f64; 2] {
    [p.x, p.y]
}

/// Plans, draws and summarises.
pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    let map = load_any_map(&args.map)?;
    crate::output::prepare_dir(&args.out, &["plan.png", "plan.json"])?;
    let pick = |given: Option<[f64; 2]>, from_sidecar: Option<Point2<f64>>, which: &str| {
        given
            .map(|[x, y]| Point2::new(x, y))
            .or(from_sidecar)
            .with_context(|| format!("no --{which} given and no {which} in the map's sidecar"))
    };
    let start = pick(args.start, map.start, "start")?;
    let goal = pick(args.goal, map.goal, "goal")?;
    let planner: Planner = args.planner.parse()?;
    let params = PlannerParams {
        planner,
        seed: args.seed,
        max_iterations: args.max_iterations,
        budget_ms: args.budget_ms,
        ..Default::default()
    };
    params.validate()?;
    if let Some(r) = args.inflate_m
        && !(r.is_finite() && r >= 0.0)
    {
        bail!("--inflate-m must be a finite number ≥ 0, got {r}");
    }
    let occ =
        Occupancy::from_blocked_cells(map.geometry, &map.blocked, args.inflate_m.unwrap_or(0.0))?;
    // The search and the smoothing apart: the budget counts the search only.
    let clock = std::time::Instant::now();
    let found = search(&occ, start, goal, &params)
        .with_context(|| format!("planning on {}", args.map.display()))?;
    let search_ms = clock.elapsed().as_secs_f64() * 1e3;
    let smoothed = smooth_result(&occ, &found, &params);
    let result = Plan::from_search(found, smoothed);
    let summary = Summary {
        map: args.map.display().to_string(),
        start: xy(&start),
        goal: xy(&goal),
        inflate_m: args.inflate_m,
        params: &params,
        iterations: result.iterations,
        budget_used_ms: result.budget_used_ms,
        tree_nodes: result.trees.iter().map(|t| t.len()).sum(),
        escaped_to: result.escaped_to.as_ref().map(xy),
        raw_length_m: path_length(&result.raw),
        smoothed_length_m: path_length(&result.smoothed),
        raw: result.raw.iter().map(xy).collect(),
        smoothed: result.smoothed.iter().map(xy).collect(),
    };
    let png = args.out.join("plan.png");
    let mut picture = draw(
        &args.map,
        args.inflate_m.is_some(),
        &occ,
        &result,
        start,
        goal,
    );
    picture.title = format!("{} — {planner}", picture.title);
    picture.subtitle = format!(
        "seed {} · {} iterations · {} tree nodes · raw {:.2} m → smoothed {:.2} m",
        args.seed,
        summary.iterations,
        summary.tree_nodes,
        summary.raw_length_m,
        summary.smoothed_length_m
    );
    crate::output::save_picture(&picture, &png)?;
    let json = args.out.join("plan.json");
    crate::output::write_json(&json, &summary)?;

    outln!(
        "{}: {} (seed {}) from ({:.3}, {:.3}) to ({:.3}, {:.3}) m",
        map.name,
        planner,
        args.seed,
        start.x,
        start.y,
        goal.x,
        goal.y
    )?;
    if let Some(e) = result.escaped_to {
        outln!(
            "start was in the safety zone: escaped to ({:.3}, {:.3}) m",
            e.x,
            e.y
        )?;
    }
    outln!(
        "{} iterations, {} tree nodes; raw path {} points {:.3} m; smoothed {} points {:.3} m",
        summary.iterations,
        summary.tree_nodes,
        result.raw.len(),
        summary.raw_length_m,
        result.smoothed.len(),
        summary.smoothed_length_m
    )?;
    outln!(
        "planning budget used {:.2} ms (the search's collision checks, counted); the search took {:.2} ms here",
        result.budget_used_ms,
        search_ms
    )?;
    outln!("wrote {} and {}", png.display(), json.display())?;
    Ok(())
}

/// The picture. Dark cells of the map are drawn black and the safety zone gray; for an already
/// inflated map with a `.raw.pgm` twin, the twin's dark cells are the black obstacles and the
/// rest of the blocked area is the gray zone.
fn draw(
    map_path: &Path,
    inflated_here: bool,
    occ: &Occupancy,
    plan: &Plan,
    start: Point2<f64>,
    goal: Point2<f64>,
) -> Figure {
    let g = *occ.geometry();
    let raw_twin = (!inflated_here)
        .then(|| raw_twin_of(map_path))
        .flatten()
        .and_then(|p| load_map(&p).ok())
        .filter(|m| m.geometry == g);
    // Cropped to the blocked cells, the trees and the path.
    let mut bounds = Bounds::EMPTY;
    let cell_lo = |i: usize| {
        let c = g.cell_at(i);
        Point2::new(
            g.origin_m[0] + f64::from(c.ix) * g.resolution_m,
            g.origin_m[1] + f64::from(c.iy) * g.resolution_m,
        )
    };
    for (i, class) in occ.classes().iter().enumerate() {
        if *class != CellClass::Free {
            bounds.include(cell_lo(i));
            bounds.include(cell_lo(i) + Vector2::new(g.resolution_m, g.resolution_m));
        }
    }
    for tree in &plan.trees {
        for (a, b) in tree.edges() {
            bounds.include(a);
            bounds.include(b);
        }
    }
    bounds.include_all([start, goal]);
    let bounds = bounds.padded(0.05);
    let mut canvas = Canvas::of(&bounds, bounds.map_px_per_m(g.resolution_m));
    let (mut obstacles, mut zone, mut unknown) = (false, false, false);
    for (i, class) in occ.classes().iter().enumerate() {
        let colour = match class {
            CellClass::Free => continue,
            CellClass::Safety => colour::SAFETY,
            CellClass::Unknown => colour::UNKNOWN,
            CellClass::Obstacle => match &raw_twin {
                Some(raw) if !raw.blocked[i] => colour::SAFETY,
                _ => colour::WALL,
            },
        };
        obstacles |= colour == colour::WALL;
        zone |= colour == colour::SAFETY;
        unknown |= colour == colour::UNKNOWN;
        let lo = cell_lo(i);
        canvas.rect(
            lo,
            lo + Vector2::new(g.resolution_m, g.resolution_m),
            colour,
        );
    }
    let mut legend = vec![(Swatch::Fill(colour::WHITE), "free".to_string())];
    if obstacles {
        legend.push((
            Swatch::Fill(colour::WALL),
            "obstacles (dark cells of the map)".into(),
        ));
    }
    if zone {
        legend.push((
            Swatch::Fill(colour::SAFETY),
            "safety zone (robot centre may not enter)".into(),
        ));
    }
    if unknown {
        legend.push((Swatch::Fill(colour::UNKNOWN), "unknown".into()));
    }
    for (k, tree) in plan.trees.iter().enumerate() {
        let c = if k == 0 { colour::TREE } else { colour::TREE_2 };
        for (a, b) in tree.edges() {
            canvas.line(a, b, c);
        }
    }
    match plan.trees.len() {
        0 => {}
        1 => legend.push((Swatch::Line(colour::TREE), "RRT tree".into())),
        _ => {
            legend.push((Swatch::Line(colour::TREE), "RRT tree from the start".into()));
            legend.push((
                Swatch::Line(colour::TREE_2),
                "RRT tree from the goal".into(),
            ));
        }
    }
    canvas.polyline(&plan.raw, 1, colour::RAW_PATH);
    canvas.polyline(&plan.smoothed, 2, colour::PATH);
    canvas.marker(start, 6, colour::START);
    canvas.marker(goal, 6, colour::GOAL);
    legend.push((Swatch::Line(colour::RAW_PATH), "raw RRT path".into()));
    legend.push((Swatch::Line(colour::PATH), "smoothed path".into()));
    legend.push((Swatch::Marker(colour::START), "start".into()));
    legend.push((Swatch::Marker(colour::GOAL), "goal".into()));
    let name = map_path.file_name().map_or_else(
        || map_path.display().to_string(),
        |n| n.to_string_lossy().to_string(),
    );
    let mut f = Figure::new(canvas, format!("plan on {name}"));
    f.legend = legend;
    f
}

fn raw_twin_of(map: &Path) -> Option<PathBuf> {
    if map.extension().is_some_and(|e| e == "yaml" || e == "yml") {
        return None;
    }
    let stem = map.file_stem()?.to_str()?;
    if stem.ends_with(".raw") {
        return None;
    }
    let twin = map.with_file_name(format!("{stem}.raw.pgm"));
    // Only a twin that shares the map's sidecar is the same map uninflated.
    (twin.is_file() && sidecar_path(&twin) == sidecar_path(map)).then_some(twin)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xy_arguments_parse() {
        assert_eq!(parse_xy("0.25, 1.5"), Ok([0.25, 1.5]));
        assert_eq!(parse_xy("-1,2"), Ok([-1.0, 2.0]));
        assert!(parse_xy("1").is_err());
        assert!(parse_xy("1,2,3").is_err());
        assert!(parse_xy("a,2").is_err());
        assert!(parse_xy("nan,2").is_err());
    }
}

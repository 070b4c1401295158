//! Issue 17, item 3: every picture explains itself — a title block, a plot framed with axes,
//! a legend whose swatches carry the colours drawn (the goal's the same everywhere), cropped
//! to its content, its scale stated in the report — and `run` writes `run.gif`, an animation
//! of more than one frame that changes as the run goes.

use image::{Rgb, RgbImage};
use odoless::picture::colour;
use std::path::{Path, PathBuf};
use std::process::Command;

fn odoless() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_odoless"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn scratch(tag: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("pictures_{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn ok(c: &mut Command) {
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Pixels of colour `c` in the rectangle `[x0, x1) × [y0, y1)`.
fn count(img: &RgbImage, (x0, y0, x1, y1): (u32, u32, u32, u32), c: Rgb<u8>) -> usize {
    (y0..y1.min(img.height()))
        .flat_map(|y| (x0..x1.min(img.width())).map(move |x| (x, y)))
        .filter(|&(x, y)| *img.get_pixel(x, y) == c)
        .count()
}

/// Dark (text) pixels in the rectangle.
fn dark(img: &RgbImage, (x0, y0, x1, y1): (u32, u32, u32, u32)) -> usize {
    (y0..y1.min(img.height()))
        .flat_map(|y| (x0..x1.min(img.width())).map(move |x| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|v| *v < 90))
        .count()
}

/// The picture has a title (text in its top 45 px, where no plot is), and a legend on its
/// right showing each of `legend` colours as a swatch (beside the plot, where nothing of
/// the map is drawn).
fn assert_explains(name: &str, img: &RgbImage, legend: &[Rgb<u8>]) {
    let (w, h) = img.dimensions();
    assert!(
        dark(img, (0, 0, w, 45)) > 150,
        "{name}: no title text in the top band"
    );
    // The legend panel: the right part of the picture, right of the plot's frame.
    let frame_x = (w / 2..w)
        .rev()
        .find(|&x| (h / 3..2 * h / 3).all(|y| *img.get_pixel(x, y) == Rgb([90, 90, 90])))
        .unwrap_or_else(|| panic!("{name}: no plot frame"));
    for c in legend {
        let n = count(img, (frame_x + 1, 45, w, h), *c);
        assert!(n >= 30, "{name}: legend swatch of {c:?} has {n} pixels");
    }
    // Axis tick labels below the plot.
    assert!(
        dark(img, (0, h - 40, frame_x, h)) > 50,
        "{name}: no x tick labels"
    );
}

#[test]
fn run_writes_pictures_and_an_animation_that_explain_themselves() {
    let out = scratch("run");
    let rec = out.join("run.mcap");
    ok(odoless()
        .args(["run", "scenarios/paper-arena.toml", "--out"])
        .arg(&out)
        .arg("--record")
        .arg(&rec));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let png = image::open(out.join("map.png")).unwrap().to_rgb8();
    // The size and scale the report states are the picture's.
    let size = &report["map_png"];
    assert_eq!(size["width_px"], png.width());
    assert_eq!(size["height_px"], png.height());
    let px_per_m = size["px_per_m"].as_f64().unwrap();
    assert!(
        px_per_m >= 100.0,
        "at least a pixel a 1 cm cell: {px_per_m}"
    );
    assert_explains(
        "map.png",
        &png,
        &[
            colour::GOAL,
            colour::START,
            colour::WALL,
            colour::SAFETY,
            colour::TRUTH,
            colour::ESTIMATE,
        ],
    );
    // Walls are filled cells: at this scale a 1 cm cell is several pixels, so walls show as
    // runs of wall-coloured pixels, thousands of them.
    assert!(count(&png, (0, 0, png.width(), png.height()), colour::WALL) > 20_000);

    // run.gif: decodes, several frames, and the frames differ (the map grows, the robot moves).
    let file = std::fs::File::open(out.join("run.gif")).unwrap();
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options.read_info(file).unwrap();
    let (w, h) = (decoder.width(), decoder.height());
    let mut screen = vec![0u8; usize::from(w) * usize::from(h) * 4];
    let mut composed: Vec<Vec<u8>> = Vec::new();
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        // Lay each frame over the last (unchanged pixels are transparent).
        for y in 0..usize::from(frame.height) {
            for x in 0..usize::from(frame.width) {
                let s = (y * usize::from(frame.width) + x) * 4;
                if frame.buffer[s + 3] == 0 {
                    continue;
                }
                let d =
                    ((y + usize::from(frame.top)) * usize::from(w) + x + usize::from(frame.left))
                        * 4;
                screen[d..d + 4].copy_from_slice(&frame.buffer[s..s + 4]);
            }
        }
        composed.push(screen.clone());
    }
    let sim_time_s = report["sim_time_s"].as_f64().unwrap();
    assert!(
        composed.len() as f64 >= 3.0 * sim_time_s,
        "{} frames for {sim_time_s} s",
        composed.len()
    );
    let first = &composed[0];
    let last = &composed[composed.len() - 1];
    let changed = first
        .chunks(4)
        .zip(last.chunks(4))
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > 2000,
        "first and last frames differ by {changed} pixels"
    );
    let distinct = composed.windows(2).filter(|p| p[0] != p[1]).count();
    assert!(
        distinct > composed.len() / 2,
        "{distinct} of {} frames change",
        composed.len()
    );
    // The last frame's goal is drawn in the goal's colour, as in map.png.
    let goal = last.chunks(4).filter(|p| p[..3] == colour::GOAL.0).count();
    assert!(goal > 50, "goal pixels in the animation: {goal}");

    // The same run's other pictures: replay's map.png and plan.png on the map run wrote.
    let replay = out.join("replay");
    ok(odoless().arg("replay").arg(&rec).arg("--out").arg(&replay));
    let rpng = image::open(replay.join("map.png")).unwrap().to_rgb8();
    assert_explains(
        "replay map.png",
        &rpng,
        &[colour::WALL, colour::START, colour::ESTIMATE],
    );
    let rreport: serde_json::Value =
        serde_json::from_slice(&std::fs::read(replay.join("report.json")).unwrap()).unwrap();
    assert_eq!(rreport["map_png"]["width_px"], rpng.width());
    // Cropped to its content: the map is 3.1 m a side but its walls span 2.1 m; the plot
    // shows them with a margin of 15 cm, not the whole grid.
    let shown_m = f64::from(rpng.height()) / rreport["map_png"]["px_per_m"].as_f64().unwrap();
    assert!(shown_m < 2.9, "{shown_m} m shown (with the title and axes)");

    let plan = out.join("plan");
    ok(odoless()
        .arg("plan")
        .arg(out.join("map.yaml"))
        .args([
            "--start",
            "1.0,0.4",
            "--goal",
            "1.0,1.75",
            "--inflate-m",
            "0.12",
            "--out",
        ])
        .arg(&plan));
    let ppng = image::open(plan.join("plan.png")).unwrap().to_rgb8();
    assert_explains(
        "plan.png",
        &ppng,
        &[
            colour::GOAL,
            colour::START,
            colour::PATH,
            colour::RAW_PATH,
            colour::SAFETY,
        ],
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_scan_picture_explains_itself() {
    let out = scratch("scan");
    ok(odoless()
        .args(["sim", "scan", "scenarios/paper-arena.toml", "--out"])
        .arg(&out));
    let png = image::open(out.join("scan.png")).unwrap().to_rgb8();
    assert_explains(
        "scan.png",
        &png,
        &[colour::WORLD, colour::SCAN, colour::FLAGGED, colour::ROBOT],
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_run_without_its_animation_writes_no_gif_and_clears_an_old_one() {
    let out = scratch("nogif");
    std::fs::write(out.join("run.gif"), b"old").unwrap();
    ok(odoless()
        .args(["run", "scenarios/close-start.toml", "--no-gif", "--out"])
        .arg(&out));
    assert!(out.join("map.png").is_file());
    assert!(
        !out.join("run.gif").exists(),
        "an old run.gif is not this run's"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// A run that plans more than once (multi-goal: a plan per goal and replans as the map
/// grows) draws every plan in `map.png`, the earlier ones in their own colour with a swatch
/// in the legend, not only the last.
#[test]
fn the_map_picture_draws_the_earlier_plans() {
    let out = scratch("earlier-plans");
    ok(odoless()
        .args(["run", "scenarios/multi-goal.toml", "--no-gif", "--out"])
        .arg(&out));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert!(
        report["plans"].as_u64().unwrap_or(0) > 1,
        "{}",
        report["plans"]
    );
    let png = image::open(out.join("map.png")).unwrap().to_rgb8();
    assert_explains("map.png", &png, &[colour::EARLIER_PATH, colour::PATH]);
    // The earlier paths are drawn on the plot too, not only in the legend.
    let plot_width = png.width() * 3 / 4;
    let drawn = count(&png, (0, 0, plot_width, png.height()), colour::EARLIER_PATH);
    assert!(drawn > 200, "{drawn} pixels of earlier paths");
}

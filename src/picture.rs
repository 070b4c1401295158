//! Pictures of worlds, maps, scans, trees and paths: a [`Canvas`] in world coordinates, and the
//! [`Figure`] around it that makes it explain itself (title, axes in metres, scale bar, legend).
//!
//! Every picture odoless writes goes through both, so they all share one orientation (x to the
//! right, y up, as in the paper's figures), one palette ([`colour`]: the goal has the same
//! colour everywhere) and one frame. The text is drawn with a subset of DejaVu Sans bundled in
//! `assets/` (licence in `assets/FONT-LICENSE.txt`), so no system font is needed.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use image::{Rgb, RgbImage};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::{Point2, Vector2};
use std::path::Path;
use std::sync::OnceLock;

/// The one palette of every picture and animation. Each colour has one meaning.
pub mod colour {
    use image::Rgb;
    /// Background: free space.
    pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
    /// Text, frames and scale bars.
    pub const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
    /// Cells not yet seen.
    pub const UNKNOWN: Rgb<u8> = Rgb([228, 228, 228]);
    /// The safety zone: where the robot's centre may not go (paper Fig. 7).
    pub const SAFETY: Rgb<u8> = Rgb([188, 206, 230]);
    /// Walls and obstacles, as mapped (occupied cells).
    pub const WALL: Rgb<u8> = Rgb([35, 35, 35]);
    /// Walls and obstacles of the simulated world (its truth).
    pub const WORLD: Rgb<u8> = Rgb([110, 110, 110]);
    /// The RRT tree.
    pub const TREE: Rgb<u8> = Rgb([160, 160, 160]);
    /// A second RRT tree (bidirectional planners: the one grown from the goal).
    pub const TREE_2: Rgb<u8> = Rgb([215, 170, 110]);
    /// The planned (smoothed) path.
    pub const PATH: Rgb<u8> = Rgb([30, 80, 230]);
    /// The paths planned before the last one (replans, goals reached on the way).
    pub const EARLIER_PATH: Rgb<u8> = Rgb([125, 160, 245]);
    /// The raw RRT path before smoothing.
    pub const RAW_PATH: Rgb<u8> = Rgb([0, 175, 190]);
    /// The true trajectory (simulator).
    pub const TRUTH: Rgb<u8> = Rgb([20, 160, 60]);
    /// The SLAM's estimated trajectory.
    pub const ESTIMATE: Rgb<u8> = Rgb([220, 30, 30]);
    /// The trajectory before loop-closure optimisation.
    pub const LOCAL: Rgb<u8> = Rgb([250, 150, 0]);
    /// The start (a square).
    pub const START: Rgb<u8> = Rgb([20, 160, 60]);
    /// A goal (a square), in every picture.
    pub const GOAL: Rgb<u8> = Rgb([225, 0, 140]);
    /// Scan points.
    pub const SCAN: Rgb<u8> = Rgb([220, 30, 30]);
    /// Mixed pixels and other flagged points.
    pub const FLAGGED: Rgb<u8> = Rgb([250, 150, 0]);
    /// Moving obstacles and their tracks.
    pub const MOVER: Rgb<u8> = Rgb([150, 40, 190]);
    /// The robot's footprint.
    pub const ROBOT: Rgb<u8> = Rgb([0, 120, 60]);
    /// Loop closures the optimised graph kept.
    pub const CLOSURE: Rgb<u8> = Rgb([30, 80, 230]);
    /// Loop closures the robust loss turned down.
    pub const REJECTED: Rgb<u8> = Rgb([170, 170, 170]);

    /// Every colour above, for the animation's fixed palette.
    pub const ALL: [Rgb<u8>; 22] = [
        WHITE,
        BLACK,
        UNKNOWN,
        SAFETY,
        WALL,
        WORLD,
        TREE,
        TREE_2,
        PATH,
        EARLIER_PATH,
        RAW_PATH,
        TRUTH,
        ESTIMATE,
        LOCAL,
        START,
        GOAL,
        SCAN,
        FLAGGED,
        MOVER,
        ROBOT,
        CLOSURE,
        REJECTED,
    ];
}

/// A world rectangle that grows to hold what a picture shows, so pictures are cropped to their
/// content instead of showing a whole (mostly unknown) grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Lower-left corner, m.
    pub min_m: Point2<f64>,
    /// Upper-right corner, m.
    pub max_m: Point2<f64>,
}

impl Default for Bounds {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Bounds {
    /// Holds nothing yet.
    pub const EMPTY: Bounds = Bounds {
        min_m: Point2::new(f64::INFINITY, f64::INFINITY),
        max_m: Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
    };

    /// Grows to hold `p` (non-finite points are ignored).
    pub fn include(&mut self, p: Point2<f64>) {
        if p.x.is_finite() && p.y.is_finite() {
            self.min_m = Point2::new(self.min_m.x.min(p.x), self.min_m.y.min(p.y));
            self.max_m = Point2::new(self.max_m.x.max(p.x), self.max_m.y.max(p.y));
        }
    }

    /// Grows to hold every point.
    pub fn include_all(&mut self, points: impl IntoIterator<Item = Point2<f64>>) {
        for p in points {
            self.include(p);
        }
    }

    /// Whether nothing was included.
    pub fn is_empty(&self) -> bool {
        !(self.min_m.x <= self.max_m.x && self.min_m.y <= self.max_m.y)
    }

    /// These bounds with `margin_m` on every side (one metre around the origin when empty).
    pub fn padded(&self, margin_m: f64) -> Bounds {
        if self.is_empty() {
            return Bounds {
                min_m: Point2::new(-1.0, -1.0),
                max_m: Point2::new(1.0, 1.0),
            };
        }
        let m = Vector2::new(margin_m, margin_m);
        Bounds {
            min_m: self.min_m - m,
            max_m: self.max_m + m,
        }
    }

    /// The longer side, m.
    pub fn span_m(&self) -> f64 {
        (self.max_m.x - self.min_m.x)
            .max(self.max_m.y - self.min_m.y)
            .max(1e-6)
    }

    /// The pixel scale of a map picture of these bounds: about [`MAP_TARGET_PX`] on the longer
    /// side, but never less than one pixel per map cell up to [`MAP_MAX_PX`], so a large map is
    /// drawn large (the scale is stated in the report) rather than with cells thinner than a
    /// pixel.
    pub fn map_px_per_m(&self, resolution_m: f64) -> f64 {
        let span = self.span_m();
        let one_per_cell = 1.0 / resolution_m.max(1e-6);
        (MAP_TARGET_PX / span).max(one_per_cell.min(MAP_MAX_PX / span))
    }
}

/// The usual longer side of a map picture's plot, px.
pub const MAP_TARGET_PX: f64 = 900.0;
/// The longest side a map picture's plot grows to so that each cell keeps a pixel, px.
pub const MAP_MAX_PX: f64 = 4000.0;

/// An image that maps a world rectangle onto pixels, y up.
pub struct Canvas {
    /// The pixels.
    pub image: RgbImage,
    min_m: Point2<f64>,
    px_per_m: f64,
}

impl Canvas {
    /// A white canvas showing the world rectangle `[min_m, max_m]` at `px_per_m` pixels per metre.
    pub fn new(min_m: Point2<f64>, max_m: Point2<f64>, px_per_m: f64) -> Self {
        Self::filled(min_m, max_m, px_per_m, colour::WHITE)
    }

    /// A canvas of one colour.
    pub fn filled(min_m: Point2<f64>, max_m: Point2<f64>, px_per_m: f64, c: Rgb<u8>) -> Self {
        let w = (((max_m.x - min_m.x) * px_per_m).ceil() as u32).max(1);
        let h = (((max_m.y - min_m.y) * px_per_m).ceil() as u32).max(1);
        Self {
            image: RgbImage::from_pixel(w, h, c),
            min_m,
            px_per_m,
        }
    }

    /// A canvas of `bounds` at `px_per_m`.
    pub fn of(bounds: &Bounds, px_per_m: f64) -> Self {
        Self::new(bounds.min_m, bounds.max_m, px_per_m)
    }

    /// A canvas about `max_px` pixels on its longer side.
    pub fn fit(min_m: Point2<f64>, max_m: Point2<f64>, max_px: u32) -> Self {
        let span = (max_m.x - min_m.x).max(max_m.y - min_m.y).max(1e-6);
        Self::new(min_m, max_m, f64::from(max_px) / span)
    }

    /// Pixel scale.
    pub fn px_per_m(&self) -> f64 {
        self.px_per_m
    }

    /// The world rectangle shown: lower-left and upper-right corners, m.
    pub fn world_m(&self) -> (Point2<f64>, Point2<f64>) {
        let (w, h) = (
            f64::from(self.image.width()),
            f64::from(self.image.height()),
        );
        (self.min_m, self.min_m + Vector2::new(w, h) / self.px_per_m)
    }

    /// The pixel (column, row) of a world point, as floats.
    pub fn to_px(&self, p: Point2<f64>) -> (f64, f64) {
        let x = (p.x - self.min_m.x) * self.px_per_m;
        let y = f64::from(self.image.height()) - (p.y - self.min_m.y) * self.px_per_m;
        (x, y)
    }

    /// Sets one pixel, ignoring pixels off the canvas.
    pub fn put(&mut self, px: i64, py: i64, c: Rgb<u8>) {
        if px >= 0
            && py >= 0
            && (px as u32) < self.image.width()
            && (py as u32) < self.image.height()
        {
            self.image.put_pixel(px as u32, py as u32, c);
        }
    }

    /// A filled square dot of `radius_px` around a world point.
    pub fn dot(&mut self, p: Point2<f64>, radius_px: i64, c: Rgb<u8>) {
        let (x, y) = self.to_px(p);
        let (x, y) = (x.floor() as i64, y.floor() as i64);
        for dy in -radius_px..=radius_px {
            for dx in -radius_px..=radius_px {
                self.put(x + dx, y + dy, c);
            }
        }
    }

    /// A start or goal marker: a filled square of `radius_px` with a black outline.
    pub fn marker(&mut self, p: Point2<f64>, radius_px: i64, c: Rgb<u8>) {
        self.dot(p, radius_px + 1, colour::BLACK);
        self.dot(p, radius_px, c);
    }

    /// One map cell of side `size_m` centred on `center`, filled (at least one pixel).
    pub fn cell(&mut self, center: Point2<f64>, size_m: f64, c: Rgb<u8>) {
        let h = Vector2::new(0.5 * size_m, 0.5 * size_m);
        self.rect(center - h, center + h, c);
    }

    /// A one-pixel line between two world points.
    pub fn line(&mut self, a: Point2<f64>, b: Point2<f64>, c: Rgb<u8>) {
        let (ax, ay) = self.to_px(a);
        let (bx, by) = self.to_px(b);
        let n = ((bx - ax).abs().max((by - ay).abs()).ceil() as i64).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.put(
                (ax + t * (bx - ax)).floor() as i64,
                (ay + t * (by - ay)).floor() as i64,
                c,
            );
        }
    }

    /// A thicker line (a dot of `radius_px` at every pixel step).
    pub fn thick_line(&mut self, a: Point2<f64>, b: Point2<f64>, radius_px: i64, c: Rgb<u8>) {
        let n = ((a - b).norm() * self.px_per_m).ceil().max(1.0) as usize;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.dot(a + (b - a) * t, radius_px, c);
        }
    }

    /// A polyline through world points.
    pub fn polyline(&mut self, pts: &[Point2<f64>], radius_px: i64, c: Rgb<u8>) {
        for w in pts.windows(2) {
            self.thick_line(w[0], w[1], radius_px, c);
        }
    }

    /// The robot's rectangular footprint (`[length, width]`, m) at `pose`, outlined, with a
    /// line from its centre to its front.
    pub fn footprint(&mut self, pose: &Pose2, footprint_m: [f64; 2], c: Rgb<u8>) {
        let (hl, hw) = (0.5 * footprint_m[0], 0.5 * footprint_m[1]);
        let corners: Vec<Point2<f64>> = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw), (hl, hw)]
            .iter()
            .map(|&(x, y)| pose.transform_point(&Point2::new(x, y)))
            .collect();
        self.polyline(&corners, 1, c);
        let front = pose.transform_point(&Point2::new(hl, 0.0));
        self.thick_line(pose.position(), front, 1, c);
    }

    /// Fills the world rectangle `[min, max]` (at least one pixel).
    pub fn rect(&mut self, min: Point2<f64>, max: Point2<f64>, c: Rgb<u8>) {
        let (x0, y1) = self.to_px(min);
        let (x1, y0) = self.to_px(max);
        let (x0, y0) = (x0.floor() as i64, y0.floor() as i64);
        let (x1, y1) = (
            (x1.ceil() as i64).max(x0 + 1),
            (y1.ceil() as i64).max(y0 + 1),
        );
        for py in y0..y1 {
            for px in x0..x1 {
                self.put(px, py, c);
            }
        }
    }

    /// Writes the bare canvas as PNG (no frame).
    pub fn save(&self, path: &Path) -> Result<(), image::ImageError> {
        self.image.save(path)
    }
}

/// The bounds of a SLAM map's occupied cells (what a map picture of a log is cropped to).
pub fn slam_map_bounds(map: &odoless_slam::Map) -> Bounds {
    let mut b = Bounds::EMPTY;
    b.include_all(map.obstacle_points_m());
    b
}

/// Draws a SLAM map onto a canvas filled with [`colour::UNKNOWN`]: free cells white (when
/// `free`), occupied cells as filled [`colour::WALL`] cells. Only the cells in the canvas are
/// visited.
pub fn draw_slam_map(c: &mut Canvas, map: &odoless_slam::Map, free: bool) {
    let g = *map.geometry();
    let r = g.resolution_m;
    if free {
        let (lo, hi) = c.world_m();
        let col = |x: f64| ((x - g.origin_m[0]) / r).floor() as i64;
        let row = |y: f64| ((y - g.origin_m[1]) / r).floor() as i64;
        let (c0, c1) = (col(lo.x).max(0), col(hi.x).min(i64::from(g.width) - 1));
        let (r0, r1) = (row(lo.y).max(0), row(hi.y).min(i64::from(g.height) - 1));
        for iy in r0..=r1 {
            for ix in c0..=c1 {
                let cell = odoless_robot::Cell::new(ix as i32, iy as i32);
                if map.value(cell) < 0.0 {
                    let p = Point2::new(
                        g.origin_m[0] + (ix as f64 + 0.5) * r,
                        g.origin_m[1] + (iy as f64 + 0.5) * r,
                    );
                    c.cell(p, r, colour::WHITE);
                }
            }
        }
    }
    for p in map.obstacle_points_m() {
        c.cell(p, r, colour::WALL);
    }
}

/// How a legend entry shows its colour: as the picture draws it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Swatch {
    /// A filled area (cells, zones).
    Fill(Rgb<u8>),
    /// A line (paths, trajectories, trees).
    Line(Rgb<u8>),
    /// A small dot (points).
    Dot(Rgb<u8>),
    /// A start or goal square with its black outline.
    Marker(Rgb<u8>),
    /// An outlined rectangle (the robot's footprint).
    Outline(Rgb<u8>),
}

impl Swatch {
    /// The colour shown.
    pub fn colour(&self) -> Rgb<u8> {
        match *self {
            Swatch::Fill(c)
            | Swatch::Line(c)
            | Swatch::Dot(c)
            | Swatch::Marker(c)
            | Swatch::Outline(c) => c,
        }
    }
}

/// A canvas with what it needs to be read alone: a title (what, which run, the outcome), a
/// line of key figures, axes in metres, a scale bar and a legend of every colour and mark.
pub struct Figure {
    /// The drawing.
    pub canvas: Canvas,
    /// What, which run, the outcome: "paper-arena — PASS — reached".
    pub title: String,
    /// The key figures: "ATE 0.51 cm · 21.3 s simulated".
    pub subtitle: String,
    /// One entry per colour and mark drawn.
    pub legend: Vec<(Swatch, String)>,
}

/// Outer margin of a figure, px.
const PAD: u32 = 14;
/// Title size, px.
const TITLE_PX: f32 = 20.0;
/// Subtitle and legend size, px.
const TEXT_PX: f32 = 14.0;
/// Tick label size, px.
const TICK_PX: f32 = 12.0;
/// Length of the axis ticks, px.
const TICK_LEN: u32 = 5;
/// Height of one legend row, px.
const ROW_PX: u32 = 21;
/// Width of a legend swatch, px.
const SWATCH_W: u32 = 26;

/// Where a figure's parts lie, px.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Whole image width and height.
    pub size: (u32, u32),
    /// The plot (the canvas) in the image: left, top, width, height.
    pub plot: (u32, u32, u32, u32),
    /// The legend panel: left, top, width, height.
    pub legend: (u32, u32, u32, u32),
    /// The title block's height (from the top).
    pub title_h: u32,
}

impl Figure {
    /// A figure of `canvas` with no text yet.
    pub fn new(canvas: Canvas, title: impl Into<String>) -> Self {
        Self {
            canvas,
            title: title.into(),
            subtitle: String::new(),
            legend: Vec::new(),
        }
    }

    /// Sets the key-figures line.
    pub fn subtitle(mut self, s: impl Into<String>) -> Self {
        self.subtitle = s.into();
        self
    }

    /// Adds a legend entry.
    pub fn entry(&mut self, swatch: Swatch, label: impl Into<String>) {
        self.legend.push((swatch, label.into()));
    }

    /// The y-axis tick labels and their world values.
    fn ticks(lo: f64, hi: f64, px_per_m: f64) -> (f64, Vec<f64>) {
        // At least ~70 px between labels.
        let step = nice_step((hi - lo).max(1e-9), ((hi - lo) * px_per_m / 70.0).max(1.0));
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        let values = (first..=last).map(|k| k as f64 * step).collect();
        (step, values)
    }

    /// Where everything goes.
    pub fn layout(&self) -> Layout {
        let (pw, ph) = (self.canvas.image.width(), self.canvas.image.height());
        let (min, max) = self.canvas.world_m();
        let (ystep, yticks) = Self::ticks(min.y, max.y, self.canvas.px_per_m);
        let y_label_w = yticks
            .iter()
            .map(|v| text_width(&tick_label(*v, ystep), TICK_PX, false))
            .fold(text_width("y (m)", TICK_PX, false), f32::max)
            .ceil() as u32;
        let title_h = PAD
            + (TITLE_PX * 1.3) as u32
            + if self.subtitle.is_empty() {
                0
            } else {
                (TEXT_PX * 1.5) as u32
            }
            + 8
            + (TICK_PX * 1.4) as u32; // the "y (m)" label above the axis
        let left = PAD + y_label_w + TICK_LEN + 4;
        let bottom_h = TICK_LEN + 4 + (TICK_PX * 1.3) as u32 + PAD;
        let legend_w = self
            .legend
            .iter()
            .map(|(_, l)| text_width(l, TEXT_PX, false))
            .fold(text_width("Legend", TEXT_PX, true), f32::max)
            .max(110.0)
            .ceil() as u32
            + SWATCH_W
            + 10;
        let legend_h = ROW_PX * (self.legend.len() as u32 + 1) + 3 * ROW_PX + 8;
        let legend_left = left + pw + 2 + 24;
        let width = (legend_left + legend_w + PAD).max(
            (text_width(&self.title, TITLE_PX, true).max(text_width(
                &self.subtitle,
                TEXT_PX,
                false,
            )))
            .ceil() as u32
                + 2 * PAD,
        );
        let height = title_h + (ph + 2 + bottom_h).max(legend_h + PAD);
        Layout {
            size: (width, height),
            plot: (left + 1, title_h + 1, pw, ph),
            legend: (legend_left, title_h, legend_w, legend_h),
            title_h,
        }
    }

    /// The rows (first, past the last) that hold the subtitle and nothing else: the band
    /// between the title and the plot's axis label.
    pub fn subtitle_rows(&self) -> (u32, u32) {
        let top = (PAD as f32 + TITLE_PX * 1.3) as u32;
        (top, top + (TEXT_PX * 1.5) as u32)
    }

    /// Draws the subtitle as [`Self::render`] does.
    pub fn draw_subtitle(&self, img: &mut RgbImage) {
        if !self.subtitle.is_empty() {
            draw_text(
                img,
                PAD as f32,
                PAD as f32 + TITLE_PX * 1.3,
                TEXT_PX,
                &self.subtitle,
                Rgb([60, 60, 60]),
                false,
            );
        }
    }

    /// The finished picture.
    pub fn render(&self) -> RgbImage {
        let l = self.layout();
        let mut img = RgbImage::from_pixel(l.size.0, l.size.1, colour::WHITE);
        draw_text(
            &mut img,
            PAD as f32,
            PAD as f32,
            TITLE_PX,
            &self.title,
            colour::BLACK,
            true,
        );
        self.draw_subtitle(&mut img);
        let (px, py, pw, ph) = l.plot;
        image::imageops::replace(&mut img, &self.canvas.image, i64::from(px), i64::from(py));
        let frame = Rgb([90, 90, 90]);
        hline(&mut img, px - 1, px + pw, py - 1, frame);
        hline(&mut img, px - 1, px + pw, py + ph, frame);
        vline(&mut img, px - 1, py - 1, py + ph, frame);
        vline(&mut img, px + pw, py - 1, py + ph, frame);
        self.draw_axes(&mut img, &l);
        self.draw_legend(&mut img, &l);
        img
    }

    /// Ticks and labels in metres along the bottom and the left of the plot.
    fn draw_axes(&self, img: &mut RgbImage, l: &Layout) {
        let (px, py, pw, ph) = l.plot;
        let (min, max) = self.canvas.world_m();
        let s = self.canvas.px_per_m;
        let (xstep, xticks) = Self::ticks(min.x, max.x, s);
        for v in xticks {
            let x = px + ((v - min.x) * s).round() as u32;
            if x >= px + pw {
                continue;
            }
            vline(img, x, py + ph + 1, py + ph + 1 + TICK_LEN, colour::BLACK);
            let label = tick_label(v, xstep);
            let w = text_width(&label, TICK_PX, false);
            draw_text(
                img,
                x as f32 - w / 2.0,
                (py + ph + TICK_LEN + 3) as f32,
                TICK_PX,
                &label,
                colour::BLACK,
                false,
            );
        }
        let xl = "x (m)";
        draw_text(
            img,
            (px + pw) as f32 - text_width(xl, TICK_PX, false),
            (py + ph + TICK_LEN + 3) as f32 + TICK_PX * 1.2,
            TICK_PX,
            xl,
            Rgb([80, 80, 80]),
            false,
        );
        let (ystep, yticks) = Self::ticks(min.y, max.y, s);
        for v in yticks {
            let off = ((v - min.y) * s).round() as u32;
            if off > ph {
                continue;
            }
            let y = py + ph - off.min(ph);
            hline(img, px - 1 - TICK_LEN, px - 1, y, colour::BLACK);
            let label = tick_label(v, ystep);
            let w = text_width(&label, TICK_PX, false);
            draw_text(
                img,
                (px - TICK_LEN - 4) as f32 - w,
                y as f32 - TICK_PX * 0.6,
                TICK_PX,
                &label,
                colour::BLACK,
                false,
            );
        }
        draw_text(
            img,
            PAD as f32,
            py as f32 - TICK_PX * 1.4 - 2.0,
            TICK_PX,
            "y (m)",
            Rgb([80, 80, 80]),
            false,
        );
    }

    /// The legend entries and, below them, the scale bar.
    fn draw_legend(&self, img: &mut RgbImage, l: &Layout) {
        let (lx, ly, lw, _) = l.legend;
        draw_text(
            img,
            lx as f32,
            ly as f32,
            TEXT_PX,
            "Legend",
            colour::BLACK,
            true,
        );
        let mut y = ly + ROW_PX;
        for (swatch, label) in &self.legend {
            draw_swatch(img, lx, y + 3, *swatch);
            draw_text(
                img,
                (lx + SWATCH_W + 8) as f32,
                y as f32,
                TEXT_PX,
                label,
                colour::BLACK,
                false,
            );
            y += ROW_PX;
        }
        // The scale bar: a round length about a third of the panel's width or less.
        let s = self.canvas.px_per_m;
        let max_m = f64::from(lw.saturating_sub(10)) / s;
        let len_m = nice_floor(max_m.min(self.canvas.world_m().1.x - self.canvas.world_m().0.x));
        let len_px = ((len_m * s).round() as u32).max(1);
        y += 10;
        draw_text(
            img,
            lx as f32,
            y as f32,
            TEXT_PX,
            "Scale",
            colour::BLACK,
            true,
        );
        y += ROW_PX + 2;
        for dy in 0..4 {
            hline(img, lx, lx + len_px, y + dy, colour::BLACK);
        }
        vline(img, lx, y - 4, y + 7, colour::BLACK);
        vline(img, lx + len_px, y - 4, y + 7, colour::BLACK);
        let label = format!("{} ({:.0} px/m)", length_label(len_m), s);
        draw_text(
            img,
            lx as f32,
            (y + 8) as f32,
            TICK_PX,
            &label,
            colour::BLACK,
            false,
        );
    }

    /// Writes the finished picture as PNG.
    pub fn save(&self, path: &Path) -> Result<(), image::ImageError> {
        self.render().save(path)
    }
}

/// A swatch of a legend row at (x, y), [`SWATCH_W`] × 14 px.
fn draw_swatch(img: &mut RgbImage, x: u32, y: u32, swatch: Swatch) {
    let (w, h) = (SWATCH_W, 14);
    let fill = |img: &mut RgbImage, x0: u32, y0: u32, x1: u32, y1: u32, c: Rgb<u8>| {
        for yy in y0..y1 {
            hline(img, x0, x1, yy, c);
        }
    };
    match swatch {
        Swatch::Fill(c) => {
            fill(img, x, y, x + w, y + h, c);
            let edge = Rgb([150, 150, 150]);
            hline(img, x, x + w, y, edge);
            hline(img, x, x + w, y + h - 1, edge);
            vline(img, x, y, y + h, edge);
            vline(img, x + w - 1, y, y + h, edge);
        }
        Swatch::Line(c) => fill(img, x, y + h / 2 - 1, x + w, y + h / 2 + 2, c),
        Swatch::Dot(c) => {
            for k in 0..4 {
                let cx = x + 3 + k * 6;
                fill(img, cx, y + h / 2 - 1, cx + 3, y + h / 2 + 2, c);
            }
        }
        Swatch::Marker(c) => {
            let cx = x + w / 2;
            fill(img, cx - 6, y + 1, cx + 7, y + h, colour::BLACK);
            fill(img, cx - 5, y + 2, cx + 6, y + h - 1, c);
        }
        Swatch::Outline(c) => {
            fill(img, x + 4, y + 1, x + w - 4, y + 3, c);
            fill(img, x + 4, y + h - 3, x + w - 4, y + h - 1, c);
            fill(img, x + 4, y + 1, x + 6, y + h - 1, c);
            fill(img, x + w - 6, y + 1, x + w - 4, y + h - 1, c);
        }
    }
}

/// A horizontal line from x0 to x1 (exclusive), clipped.
fn hline(img: &mut RgbImage, x0: u32, x1: u32, y: u32, c: Rgb<u8>) {
    if y >= img.height() {
        return;
    }
    for x in x0..x1.min(img.width()) {
        img.put_pixel(x, y, c);
    }
}

/// A vertical line from y0 to y1 (exclusive), clipped.
fn vline(img: &mut RgbImage, x: u32, y0: u32, y1: u32, c: Rgb<u8>) {
    if x >= img.width() {
        return;
    }
    for y in y0..y1.min(img.height()) {
        img.put_pixel(x, y, c);
    }
}

/// A round step (1, 2 or 5 × 10^k) that cuts `span` into about `parts` or fewer.
fn nice_step(span: f64, parts: f64) -> f64 {
    let raw = span / parts.max(1.0);
    let k = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * k)
        .find(|s| *s >= raw * 0.999)
        .unwrap_or(10.0 * k)
}

/// The largest round length (1, 2 or 5 × 10^k) not above `max`.
fn nice_floor(max: f64) -> f64 {
    if !(max.is_finite() && max > 0.0) {
        return 1.0;
    }
    let k = 10f64.powf(max.log10().floor());
    [5.0, 2.0, 1.0]
        .iter()
        .map(|m| m * k)
        .find(|s| *s <= max * 1.001)
        .unwrap_or(k)
}

/// A tick value with as many decimals as its step needs.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

/// A length for the scale bar: "50 cm", "1 m", "20 m".
fn length_label(m: f64) -> String {
    if m < 0.01 {
        format!("{:.0} mm", m * 1000.0)
    } else if m < 1.0 {
        format!("{:.0} cm", m * 100.0)
    } else {
        format!("{m:.0} m")
    }
}

/// The bundled font, regular or bold.
fn font(bold: bool) -> &'static FontRef<'static> {
    static REGULAR: OnceLock<FontRef<'static>> = OnceLock::new();
    static BOLD: OnceLock<FontRef<'static>> = OnceLock::new();
    let (cell, bytes): (_, &'static [u8]) = if bold {
        (
            &BOLD,
            include_bytes!("../assets/DejaVuSans-Bold-subset.ttf"),
        )
    } else {
        (&REGULAR, include_bytes!("../assets/DejaVuSans-subset.ttf"))
    };
    // The font is part of the program (a test draws with both), not input.
    cell.get_or_init(|| FontRef::try_from_slice(bytes).expect("the bundled font parses"))
}

/// The width of `text` at `size_px`, px.
pub fn text_width(text: &str, size_px: f32, bold: bool) -> f32 {
    let f = font(bold).as_scaled(PxScale::from(size_px));
    let mut w = 0.0;
    let mut prev = None;
    for ch in text.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            w += f.kern(p, id);
        }
        w += f.h_advance(id);
        prev = Some(id);
    }
    w
}

/// Draws `text` with its top-left corner at (x, y), anti-aliased onto what is there.
pub fn draw_text(
    img: &mut RgbImage,
    x: f32,
    y: f32,
    size_px: f32,
    text: &str,
    c: Rgb<u8>,
    bold: bool,
) {
    let font = font(bold);
    let scale = PxScale::from(size_px);
    let f = font.as_scaled(scale);
    let baseline = y + f.ascent();
    let mut caret = x;
    let mut prev = None;
    for ch in text.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            caret += f.kern(p, id);
        }
        let glyph = id.with_scale_and_position(scale, point(caret, baseline));
        caret += f.h_advance(id);
        prev = Some(id);
        let Some(outline) = font.outline_glyph(glyph) else {
            continue;
        };
        let b = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            let px = b.min.x as i64 + i64::from(gx);
            let py = b.min.y as i64 + i64::from(gy);
            if px < 0 || py < 0 || px >= i64::from(img.width()) || py >= i64::from(img.height()) {
                return;
            }
            let under = img.get_pixel(px as u32, py as u32);
            let a = coverage.clamp(0.0, 1.0);
            let mix = |u: u8, t: u8| (f32::from(u) * (1.0 - a) + f32::from(t) * a).round() as u8;
            let blended = Rgb([
                mix(under[0], c[0]),
                mix(under[1], c[1]),
                mix(under[2], c[2]),
            ]);
            img.put_pixel(px as u32, py as u32, blended);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_steps_and_labels() {
        assert_eq!(nice_step(2.0, 4.0), 0.5);
        assert_eq!(nice_step(30.0, 5.0), 10.0);
        assert_eq!(nice_floor(0.7), 0.5);
        assert_eq!(nice_floor(3.0), 2.0);
        assert_eq!(tick_label(1.5, 0.5), "1.5");
        assert_eq!(tick_label(-0.0000001, 0.5), "0.0");
        assert_eq!(tick_label(20.0, 10.0), "20");
        assert_eq!(length_label(0.5), "50 cm");
    }

    #[test]
    fn bounds_grow_and_pad() {
        let mut b = Bounds::EMPTY;
        assert!(b.is_empty());
        b.include(Point2::new(1.0, 2.0));
        b.include(Point2::new(3.0, -1.0));
        b.include(Point2::new(f64::NAN, 0.0));
        let p = b.padded(0.5);
        assert_eq!(p.min_m, Point2::new(0.5, -1.5));
        assert_eq!(p.max_m, Point2::new(3.5, 2.5));
        // A 60 m map at 1 cm keeps a pixel per cell up to MAP_MAX_PX.
        let big = Bounds {
            min_m: Point2::new(0.0, 0.0),
            max_m: Point2::new(30.0, 10.0),
        };
        assert_eq!(big.map_px_per_m(0.01), 100.0);
        assert_eq!(big.map_px_per_m(0.05), 30.0);
    }

    #[test]
    fn a_figure_has_its_title_plot_and_legend_where_its_layout_says() {
        let mut c = Canvas::filled(
            Point2::new(0.0, 0.0),
            Point2::new(2.0, 1.0),
            200.0,
            colour::UNKNOWN,
        );
        c.marker(Point2::new(1.0, 0.5), 5, colour::GOAL);
        let mut f = Figure::new(c, "test — PASS").subtitle("ATE 1 cm");
        f.entry(Swatch::Marker(colour::GOAL), "goal");
        let img = f.render();
        let l = f.layout();
        assert_eq!(img.dimensions(), l.size);
        assert_eq!((l.plot.2, l.plot.3), (400, 200));
        // Text in the title block: dark pixels above the plot.
        let dark = |x0: u32, y0: u32, x1: u32, y1: u32| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| img.get_pixel(x, y)[0] < 100)
                .count()
        };
        assert!(dark(0, 0, l.size.0, l.title_h / 2) > 50);
        // The legend's goal swatch has the goal's colour.
        let (lx, ly, lw, lh) = l.legend;
        let goal = (ly..ly + lh)
            .flat_map(|y| (lx..lx + lw).map(move |x| (x, y)))
            .filter(|&(x, y)| *img.get_pixel(x, y) == colour::GOAL)
            .count();
        assert!(goal > 50, "{goal}");
        assert!(text_width("Legend", 14.0, true) > text_width("Leg", 14.0, true));
    }
}

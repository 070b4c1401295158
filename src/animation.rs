//! `run.gif`: a run as an animation — the map growing, the robot's footprint, the scan, the
//! trajectories, the planned path and the movers — at a few frames per simulated second.
//!
//! The run keeps only what each frame needs, cheaply: a snapshot every few scans holds the
//! occupied cells that appeared or vanished since the last one (not the whole map), the scan
//! thinned out, the path and the movers. The frames are drawn after the run, through the same
//! [`Figure`] as every picture, and written with the fixed palette of [`colour`] (no colour
//! quantiser), each frame keeping only the pixels that changed.

use crate::output::{self, OutputError};
use crate::picture::{Bounds, Canvas, Figure, Layout, Swatch, colour};
use image::{Rgb, RgbImage};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;
use std::collections::HashSet;
use std::path::Path;

/// Frames per simulated second.
pub const FRAMES_PER_S: f64 = 4.0;
/// Playback speed: simulated seconds per second of animation.
pub const PLAYBACK_SPEED: f64 = 2.0;
/// The plot's longer side, px (the legend and axes come beside it).
pub const PLOT_PX: f64 = 420.0;
/// Every how many beams the scan is drawn.
const SCAN_EVERY_BEAMS: usize = 3;

/// A map cell by its position: (x, y) / cell side, rounded.
type CellKey = (i32, i32);

/// One moment of the run.
struct Snapshot {
    stamp_s: f64,
    /// How many poses of the trajectories were known then.
    trail_len: usize,
    truth: Pose2,
    added: Vec<(i32, i32)>,
    removed: Vec<(i32, i32)>,
    scan_m: Vec<[f32; 2]>,
    path: Vec<Point2<f64>>,
    /// Centre and radius of each mover present, m.
    movers: Vec<[f64; 3]>,
}

/// What one snapshot is made of, borrowed from the loop.
pub struct Moment<'a> {
    /// Stamp of the scan, s.
    pub stamp_s: f64,
    /// Poses of the trajectories so far.
    pub trail_len: usize,
    /// The true pose (simulator).
    pub truth: Pose2,
    /// The SLAM map now.
    pub map: &'a odoless_slam::Map,
    /// The scan's points in the world, m.
    pub scan_m: &'a [Point2<f64>],
    /// The planned path now.
    pub path: Option<&'a [Point2<f64>]>,
    /// Centre and radius of each mover present, m.
    pub movers: Vec<[f64; 3]>,
}

/// The animation being collected during a run.
pub struct Animation {
    every_scans: u64,
    scans_seen: u64,
    footprint_m: [f64; 2],
    occupied: Occupied,
    frames: Vec<Snapshot>,
}

/// How the frames are framed: the world shown, the run's title, the goals.
pub struct View<'a> {
    /// The world rectangle shown.
    pub bounds: Bounds,
    /// The title of every frame.
    pub title: String,
    /// The goals.
    pub goals: &'a [Point2<f64>],
    /// The true trajectory (trimmed to each frame's moment).
    pub truth: &'a [(f64, Pose2)],
    /// The estimated trajectory.
    pub estimate: &'a [(f64, Pose2)],
}

impl Animation {
    /// An animation of a loop running at one scan every `scan_period_s`.
    pub fn new(scan_period_s: f64, footprint_m: [f64; 2]) -> Self {
        let every = (1.0 / (FRAMES_PER_S * scan_period_s.max(1e-6)))
            .round()
            .max(1.0);
        Self {
            every_scans: every as u64,
            scans_seen: 0,
            footprint_m,
            occupied: Occupied::default(),
            frames: Vec::new(),
        }
    }

    /// Counts one scan; whether a snapshot is due on it (the first scan, then every few).
    pub fn due(&mut self) -> bool {
        self.scans_seen += 1;
        (self.scans_seen - 1).is_multiple_of(self.every_scans)
    }

    /// The frames collected.
    pub fn frames(&self) -> usize {
        self.frames.len()
    }

    /// Keeps one moment: the cells that changed since the last one, the rest as given.
    pub fn snapshot(&mut self, m: Moment<'_>) {
        let (added, removed) = self.occupied.update(m.map);
        self.frames.push(Snapshot {
            stamp_s: m.stamp_s,
            trail_len: m.trail_len,
            truth: m.truth,
            added,
            removed,
            scan_m: m
                .scan_m
                .iter()
                .step_by(SCAN_EVERY_BEAMS)
                .map(|p| [p.x as f32, p.y as f32])
                .collect(),
            path: m.path.map(<[_]>::to_vec).unwrap_or_default(),
            movers: m.movers,
        });
    }

    /// Draws every frame and writes them as an endlessly looping GIF; returns the frames
    /// written.
    pub fn write_gif(&self, path: &Path, view: &View<'_>) -> Result<usize, OutputError> {
        let io = |e: gif::EncodingError| output::at(path)(std::io::Error::other(e));
        let palette = Palette::new();
        let px_per_m = PLOT_PX / view.bounds.span_m();
        let mut cells: HashSet<(i32, i32)> = HashSet::new();
        let file = std::fs::File::create(path).map_err(output::at(path))?;
        let mut encoder: Option<gif::Encoder<std::io::BufWriter<std::fs::File>>> = None;
        let mut file = Some(std::io::BufWriter::new(file));
        let mut previous: Option<Vec<u8>> = None;
        let mut frames = FrameIndices::default();
        let delay_cs = (100.0 / (FRAMES_PER_S * PLAYBACK_SPEED)).round() as u16;
        for (k, snap) in self.frames.iter().enumerate() {
            for c in &snap.removed {
                cells.remove(c);
            }
            cells.extend(snap.added.iter().copied());
            let figure = self.frame(view, snap, &cells, px_per_m);
            let (indices, (w, h)) = frames.indices(&figure, &palette);
            let (w, h) = (w as u16, h as u16);
            if encoder.is_none() {
                let writer = file.take().ok_or_else(|| {
                    output::at(path)(std::io::Error::other("the GIF was started twice"))
                })?;
                let mut e = gif::Encoder::new(writer, w, h, &palette.rgb).map_err(io)?;
                e.set_repeat(gif::Repeat::Infinite).map_err(io)?;
                encoder = Some(e);
            }
            let last = k + 1 == self.frames.len();
            let frame = delta_frame(previous.as_deref(), &indices, w, h, palette.transparent);
            if let (Some(e), Some(mut frame)) = (encoder.as_mut(), frame) {
                // The last frame stays up a while before the loop starts again.
                frame.delay = if last { 300 } else { delay_cs };
                e.write_frame(&frame).map_err(io)?;
            }
            previous = Some(indices);
        }
        match encoder {
            Some(e) => {
                e.into_inner().map_err(io)?;
                Ok(self.frames.len())
            }
            None => Err(output::at(path)(std::io::Error::other(
                "no frames to animate",
            ))),
        }
    }

    /// The figure of one moment.
    fn frame(
        &self,
        view: &View<'_>,
        snap: &Snapshot,
        cells: &HashSet<(i32, i32)>,
        px_per_m: f64,
    ) -> Figure {
        let b = view.bounds;
        let mut c = Canvas::new(b.min_m, b.max_m, px_per_m);
        let cell_m = self.occupied.cell_m();
        for &(ix, iy) in cells {
            let p = Point2::new(f64::from(ix) * cell_m, f64::from(iy) * cell_m);
            c.cell(p, cell_m, colour::WALL);
        }
        let trail = |t: &[(f64, Pose2)]| -> Vec<Point2<f64>> {
            t.iter()
                .take(snap.trail_len)
                .map(|(_, p)| p.position())
                .collect()
        };
        c.polyline(&snap.path, 0, colour::PATH);
        c.polyline(&trail(view.truth), 1, colour::TRUTH);
        c.polyline(&trail(view.estimate), 0, colour::ESTIMATE);
        for m in &snap.movers {
            disc(&mut c, Point2::new(m[0], m[1]), m[2], colour::MOVER);
        }
        c.footprint(&snap.truth, self.footprint_m, colour::ROBOT);
        for p in &snap.scan_m {
            c.dot(
                Point2::new(f64::from(p[0]), f64::from(p[1])),
                1,
                colour::SCAN,
            );
        }
        if let Some((_, s)) = view.truth.first().or(view.estimate.first()) {
            c.marker(s.position(), 4, colour::START);
        }
        for g in view.goals {
            c.marker(*g, 4, colour::GOAL);
        }
        let mut f = Figure::new(c, view.title.clone());
        f.subtitle = format!(
            "t = {:.1} s simulated ({PLAYBACK_SPEED:.0}× real time)",
            snap.stamp_s
        );
        f.legend = vec![
            (Swatch::Fill(colour::WALL), "walls (mapped so far)".into()),
            (Swatch::Dot(colour::SCAN), "laser scan".into()),
            (Swatch::Outline(colour::ROBOT), "robot (true pose)".into()),
            (Swatch::Line(colour::TRUTH), "true trajectory".into()),
            (Swatch::Line(colour::ESTIMATE), "SLAM estimate".into()),
            (Swatch::Line(colour::PATH), "planned path".into()),
        ];
        if self.frames.iter().any(|s| !s.movers.is_empty()) {
            f.legend
                .push((Swatch::Fill(colour::MOVER), "movers".into()));
        }
        f.legend
            .push((Swatch::Marker(colour::START), "start".into()));
        f.legend.push((Swatch::Marker(colour::GOAL), "goal".into()));
        f
    }
}

/// The map's occupied cells at the last snapshot, as a bitmap over its grid, so that the
/// cells that changed come from comparing words rather than from hashing every cell: a
/// snapshot of a 30 m building then costs a fraction of a millisecond.
#[derive(Default)]
struct Occupied {
    geometry: Option<odoless_robot::GridGeometry>,
    bits: Vec<u64>,
}

impl Occupied {
    /// The cell side, m.
    fn cell_m(&self) -> f64 {
        self.geometry.map_or(0.01, |g| g.resolution_m)
    }

    /// A cell's key, by position rather than by index, so that a map that grows (and moves
    /// its origin) keeps its cells' keys.
    fn key(g: &odoless_robot::GridGeometry, index: usize) -> (i32, i32) {
        let c = g.center_of(g.cell_at(index));
        (
            (c.x / g.resolution_m).round() as i32,
            (c.y / g.resolution_m).round() as i32,
        )
    }

    /// The cells that became occupied and those that stopped being, since the last call.
    fn update(&mut self, map: &odoless_slam::Map) -> (Vec<CellKey>, Vec<CellKey>) {
        let g = *map.geometry();
        let n = g.width as usize * g.height as usize;
        let mut bits = vec![0u64; n.div_ceil(64)];
        for c in map.occupied_cells() {
            if let Some(i) = g.index_of(c) {
                bits[i / 64] |= 1 << (i % 64);
            }
        }
        let keys =
            |geometry: &odoless_robot::GridGeometry, words: &[u64], mask: &dyn Fn(usize) -> u64| {
                let mut out = Vec::new();
                for (w, word) in words.iter().enumerate() {
                    let mut b = *word & mask(w);
                    while b != 0 {
                        let i = w * 64 + b.trailing_zeros() as usize;
                        out.push(Self::key(geometry, i));
                        b &= b - 1;
                    }
                }
                out
            };
        let (added, removed) = match self.geometry {
            Some(old) if old == g => (
                keys(&g, &bits, &|w| !self.bits[w]),
                keys(&g, &self.bits, &|w| !bits[w]),
            ),
            // The grid grew (or this is the first snapshot): every cell of the old grid is
            // taken away and every cell of the new one put in.
            Some(old) => (
                keys(&g, &bits, &|_| u64::MAX),
                keys(&old, &self.bits, &|_| u64::MAX),
            ),
            None => (keys(&g, &bits, &|_| u64::MAX), Vec::new()),
        };
        self.geometry = Some(g);
        self.bits = bits;
        (added, removed)
    }
}

/// The palette indices of an animation's frames, drawn cheaply: the frames differ only in
/// their plot and their subtitle, so the first is rendered whole and each next one only
/// there (the title, axes and legend, most of the text, are drawn once). The same indices as
/// rendering every frame whole (test `frames_drawn_in_part_are_the_whole_renders`).
#[derive(Default)]
struct FrameIndices {
    /// The first frame's render and layout, its subtitle band white, and its indices.
    base: Option<(RgbImage, Layout, Vec<u8>)>,
    /// Where each next frame's subtitle is drawn: the base, its band restored every frame.
    work: RgbImage,
    /// How many frames were rendered whole.
    whole: usize,
}

impl FrameIndices {
    /// The palette indices of `figure`'s render and its size, px.
    fn indices(&mut self, figure: &Figure, palette: &Palette) -> (Vec<u8>, (u32, u32)) {
        let layout = figure.layout();
        let (top, bottom) = figure.subtitle_rows();
        let Some((blank, base_layout, base_indices)) = self.base.as_ref().filter(|b| b.1 == layout)
        else {
            let image = figure.render();
            let indices = palette.indices(&image);
            self.whole += 1;
            let mut blank = image.clone();
            for y in top..bottom.min(blank.height()) {
                for x in 0..blank.width() {
                    blank.put_pixel(x, y, colour::WHITE);
                }
            }
            self.work = blank.clone();
            self.base = Some((blank, layout, indices.clone()));
            return (indices, layout.size);
        };
        let w = base_layout.size.0 as usize;
        let mut indices = base_indices.clone();
        // The subtitle band, drawn again on white.
        let rows = top as usize..(bottom.min(blank.height()) as usize);
        let band = 3 * w * rows.start..3 * w * rows.end;
        let work: &mut [u8] = &mut self.work;
        work[band.clone()].copy_from_slice(&blank.as_raw()[band.clone()]);
        figure.draw_subtitle(&mut self.work);
        palette.index_row(
            &self.work.as_raw()[band],
            &mut indices[w * rows.start..w * rows.end],
        );
        // The plot: the canvas's pixels where render() puts them.
        let (px, py, pw, ph) = layout.plot;
        let canvas = &figure.canvas.image;
        let cw = canvas.width() as usize;
        let (n, rows) = ((pw as usize).min(cw), ph.min(canvas.height()) as usize);
        for (y, src) in canvas.as_raw().chunks_exact(3 * cw).take(rows).enumerate() {
            let at = (py as usize + y) * w + px as usize;
            palette.index_row(&src[..3 * n], &mut indices[at..at + n]);
        }
        (indices, layout.size)
    }
}

/// A filled disc of `radius_m`.
fn disc(c: &mut Canvas, centre: Point2<f64>, radius_m: f64, col: Rgb<u8>) {
    let (cx, cy) = c.to_px(centre);
    let r = (radius_m * c.px_per_m()).max(1.0);
    let ri = r.ceil() as i64;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            if ((dx * dx + dy * dy) as f64) <= r * r {
                c.put(cx.floor() as i64 + dx, cy.floor() as i64 + dy, col);
            }
        }
    }
}

/// The frame of the pixels that changed since `previous` (all of them for the first): the
/// box around them, unchanged pixels in it transparent. `None` when nothing changed.
fn delta_frame(
    previous: Option<&[u8]>,
    now: &[u8],
    w: u16,
    h: u16,
    transparent: u8,
) -> Option<gif::Frame<'static>> {
    let (wu, hu) = (usize::from(w), usize::from(h));
    let Some(prev) = previous.filter(|p| p.len() == now.len()) else {
        return Some(gif::Frame {
            width: w,
            height: h,
            buffer: now.to_vec().into(),
            ..gif::Frame::default()
        });
    };
    let (mut x0, mut y0, mut x1, mut y1) = (wu, hu, 0, 0);
    for (y, (a, b)) in prev.chunks_exact(wu).zip(now.chunks_exact(wu)).enumerate() {
        if a == b {
            continue;
        }
        let first = a.iter().zip(b).position(|(p, q)| p != q).unwrap_or(0);
        let last = a.iter().zip(b).rposition(|(p, q)| p != q).unwrap_or(0);
        (x0, y0, x1, y1) = (x0.min(first), y0.min(y), x1.max(last), y1.max(y));
    }
    if x0 > x1 {
        // Nothing changed: one transparent pixel carries the frame's delay.
        return Some(gif::Frame {
            width: 1,
            height: 1,
            buffer: vec![transparent].into(),
            transparent: Some(transparent),
            ..gif::Frame::default()
        });
    }
    let mut buffer = Vec::with_capacity((x1 - x0 + 1) * (y1 - y0 + 1));
    for y in y0..=y1 {
        for x in x0..=x1 {
            let i = y * wu + x;
            buffer.push(if prev[i] == now[i] {
                transparent
            } else {
                now[i]
            });
        }
    }
    Some(gif::Frame {
        left: x0 as u16,
        top: y0 as u16,
        width: (x1 - x0 + 1) as u16,
        height: (y1 - y0 + 1) as u16,
        buffer: buffer.into(),
        transparent: Some(transparent),
        ..gif::Frame::default()
    })
}

/// The GIF's fixed palette: the picture colours, a gray ramp for the anti-aliased text, and a
/// transparent index; a lookup table takes each colour to its nearest entry.
struct Palette {
    rgb: Vec<u8>,
    transparent: u8,
    lut: Vec<u8>,
}

impl Palette {
    fn new() -> Self {
        let mut colours: Vec<Rgb<u8>> = colour::ALL.to_vec();
        for k in 0..32u8 {
            let v = k * 8 + k / 4;
            colours.push(Rgb([v, v, v]));
        }
        let transparent = colours.len() as u8;
        colours.push(colour::WHITE);
        let rgb: Vec<u8> = colours.iter().flat_map(|c| c.0).collect();
        let usable = &colours[..usize::from(transparent)];
        let mut lut = vec![0u8; 1 << 15];
        for (key, slot) in lut.iter_mut().enumerate() {
            let q = |shift: usize| (((key >> shift) & 31) as i32) * 8 + 4;
            let (r, g, b) = (q(10), q(5), q(0));
            let nearest = usable
                .iter()
                .enumerate()
                .min_by_key(|(_, c)| {
                    let d = |a: u8, b: i32| (i32::from(a) - b).pow(2);
                    2 * d(c[0], r) + 4 * d(c[1], g) + 3 * d(c[2], b)
                })
                .map_or(0, |(i, _)| i);
            *slot = nearest as u8;
        }
        // The pictures' own colours map to themselves exactly (the first of equal ones).
        for (i, c) in colour::ALL.iter().enumerate().rev() {
            lut[key(c)] = i as u8;
        }
        Self {
            rgb,
            transparent,
            lut,
        }
    }

    /// The palette index of every pixel.
    fn indices(&self, image: &RgbImage) -> Vec<u8> {
        image.pixels().map(|p| self.lut[key(p)]).collect()
    }

    /// The palette indices of the RGB bytes `rgb` into `out` (one per three bytes).
    fn index_row(&self, rgb: &[u8], out: &mut [u8]) {
        for (o, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
            *o = self.lut[key(&Rgb([p[0], p[1], p[2]]))];
        }
    }
}

/// The lookup key of a colour: 5 bits a channel.
fn key(p: &Rgb<u8>) -> usize {
    (usize::from(p[0] >> 3) << 10) | (usize::from(p[1] >> 3) << 5) | usize::from(p[2] >> 3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn palette_colours_map_to_themselves() {
        let p = Palette::new();
        for c in colour::ALL {
            let img = RgbImage::from_pixel(1, 1, c);
            let i = usize::from(p.indices(&img)[0]);
            let back = [p.rgb[3 * i], p.rgb[3 * i + 1], p.rgb[3 * i + 2]];
            assert_eq!(back, c.0, "{c:?}");
        }
    }

    /// Frames drawn only in their plot and subtitle are, index for index, what rendering
    /// each whole gives (a subtitle of another width too).
    #[test]
    fn frames_drawn_in_part_are_the_whole_renders() {
        let params = odoless_slam::SlamParams::default();
        let mut map = odoless_slam::Map::new(&params);
        let mut animation = Animation::new(0.025, [0.3, 0.2]);
        let mut truth = Vec::new();
        for k in 0..6 {
            let pose = Pose2::new(0.5 + 0.1 * f64::from(k), 1.0, 0.2 * f64::from(k));
            let wall: Vec<Point2<f64>> = (0..40)
                .map(|i| Point2::new(1.0 + 0.01 * f64::from(k), -0.5 + 0.025 * f64::from(i)))
                .collect();
            map.insert(&pose, &wall);
            truth.push((f64::from(k), pose));
            let scan: Vec<Point2<f64>> = wall.iter().map(|p| pose.transform_point(p)).collect();
            animation.snapshot(Moment {
                // The last stamp takes five digits: a wider subtitle.
                stamp_s: if k == 5 { 12345.0 } else { f64::from(k) },
                trail_len: truth.len(),
                truth: pose,
                map: &map,
                scan_m: &scan,
                path: Some(&[Point2::new(0.5, 1.0), Point2::new(1.5, 1.2)]),
                movers: vec![[1.2, 0.4, 0.1]],
            });
        }
        let view = View {
            bounds: Bounds {
                min_m: Point2::new(0.0, 0.0),
                max_m: Point2::new(2.5, 2.0),
            },
            title: "a test — frames".into(),
            goals: &[Point2::new(1.5, 1.2)],
            truth: &truth,
            estimate: &truth,
        };
        let palette = Palette::new();
        let px_per_m = PLOT_PX / view.bounds.span_m();
        let mut cells = HashSet::new();
        let mut frames = FrameIndices::default();
        for snap in &animation.frames {
            for c in &snap.removed {
                cells.remove(c);
            }
            cells.extend(snap.added.iter().copied());
            let figure = animation.frame(&view, snap, &cells, px_per_m);
            let whole = figure.render();
            let (indices, size) = frames.indices(&figure, &palette);
            assert_eq!(size, whole.dimensions());
            assert!(
                indices == palette.indices(&whole),
                "frame at {} s",
                snap.stamp_s
            );
        }
        assert_eq!(frames.whole, 1, "frames rendered whole");
    }

    #[test]
    fn a_delta_frame_holds_only_the_changed_box() {
        let a = vec![0u8; 100];
        let mut b = a.clone();
        b[3 * 10 + 4] = 5;
        b[6 * 10 + 7] = 6;
        let f = delta_frame(Some(&a), &b, 10, 10, 9).unwrap();
        assert_eq!((f.left, f.top, f.width, f.height), (4, 3, 4, 4));
        assert_eq!(f.buffer[0], 5);
        assert_eq!(f.buffer[1], 9);
        assert_eq!(f.buffer[15], 6);
    }
}

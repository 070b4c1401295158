//! PNG pictures of worlds, maps, scans, trees and paths: a canvas in world coordinates.
//!
//! Every figure odoless writes goes through [`Canvas`], so they all share one orientation
//! (x to the right, y up, as in the paper's figures) and one scale.

use image::{Rgb, RgbImage};
use odoless_robot::nalgebra::Point2;
use std::path::Path;

/// Some colours used across figures.
pub mod colour {
    use image::Rgb;
    /// Background (free space).
    pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
    /// Obstacles and map points.
    pub const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
    /// The safety zone (paper Fig. 7).
    pub const GRAY: Rgb<u8> = Rgb([170, 170, 170]);
    /// Light gray for unknown cells or the RRT tree.
    pub const LIGHT_GRAY: Rgb<u8> = Rgb([215, 215, 215]);
    /// Scan points, estimated trajectory.
    pub const RED: Rgb<u8> = Rgb([220, 30, 30]);
    /// Planned path.
    pub const BLUE: Rgb<u8> = Rgb([30, 80, 230]);
    /// True trajectory, start marker.
    pub const GREEN: Rgb<u8> = Rgb([20, 160, 60]);
    /// Mixed pixels and other flagged points.
    pub const ORANGE: Rgb<u8> = Rgb([250, 150, 0]);
    /// Tracked movers.
    pub const PURPLE: Rgb<u8> = Rgb([150, 40, 190]);
}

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
        let w = (((max_m.x - min_m.x) * px_per_m).ceil() as u32).max(1);
        let h = (((max_m.y - min_m.y) * px_per_m).ceil() as u32).max(1);
        Self {
            image: RgbImage::from_pixel(w, h, colour::WHITE),
            min_m,
            px_per_m,
        }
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

    /// Fills the world rectangle `[min, max]`.
    pub fn rect(&mut self, min: Point2<f64>, max: Point2<f64>, c: Rgb<u8>) {
        let (x0, y1) = self.to_px(min);
        let (x1, y0) = self.to_px(max);
        for py in y0.floor() as i64..y1.ceil() as i64 {
            for px in x0.floor() as i64..x1.ceil() as i64 {
                self.put(px, py, c);
            }
        }
    }

    /// Writes the canvas as PNG.
    pub fn save(&self, path: &Path) -> Result<(), image::ImageError> {
        self.image.save(path)
    }
}

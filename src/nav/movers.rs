//! The loop's side of the moving obstacles (issue 15): which returns of a scan are movers (they
//! land where the map knows free space, away from anything mapped), the beams to keep out of
//! the SLAM map (those that hit a tracked mover where it is predicted to be), and the path
//! checked against the movers' predicted motion over the next seconds. The tracking itself is
//! [`odoless_planner::movers`]. Only scans come in: nothing of the simulator's movers.

use odoless_planner::Occupancy;
use odoless_planner::movers::Track;
use odoless_robot::nalgebra::{Point2, Vector2};
use odoless_robot::{LaserSpec, Pose2, Scan};
use odoless_slam::{BeamDirections, Map, ScoreGrid};

/// The movers' predicted motion is checked every this many seconds, s.
const PREDICTION_STEP_S: f64 = 0.1;

/// A track younger than this, s, has a rough direction: 20° off on the crossing movers one
/// second in (the filter's own velocity σ, 0.08 m/s at steady state, says more, and would
/// rule every way out).
pub const YOUNG_TRACK_S: f64 = 2.0;

/// How far a young track's direction may be off either way, radians: a way out of its path
/// must be clear of all three directions.
const YOUNG_SPREAD_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// A tracked mover in the frame the robot navigates in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mover {
    /// Where it is now.
    pub position: Point2<f64>,
    /// Its velocity, m/s.
    pub velocity: Vector2<f64>,
    /// Its body's radius as the laser saw it, m.
    pub radius_m: f64,
    /// How long it has been tracked, s: a young track's velocity is still rough.
    pub tracked_s: f64,
}

impl Mover {
    /// `track` moved into the navigation frame (`frame` ∘ the SLAM's local frame), predicted
    /// to `stamp_s`.
    pub fn from_track(track: &Track, frame: &Pose2, stamp_s: f64) -> Self {
        let p = track.position_after(stamp_s - track.stamp_s);
        let (s, c) = frame.theta().sin_cos();
        let v = track.velocity();
        Self {
            position: frame.transform_point(&p),
            velocity: Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y),
            radius_m: track.radius_m,
            tracked_s: stamp_s - track.born_s,
        }
    }

    /// Where it is predicted `t_s` from now.
    pub fn at(&self, t_s: f64) -> Point2<f64> {
        self.position + self.velocity * t_s
    }

    /// The directions it may be walking in: its velocity, and for a young track (see
    /// [`YOUNG_TRACK_S`]) that velocity turned [`YOUNG_SPREAD_RAD`] either way.
    fn possible(&self) -> impl Iterator<Item = Self> + '_ {
        let spread = if self.tracked_s < YOUNG_TRACK_S {
            &[0.0, -YOUNG_SPREAD_RAD, YOUNG_SPREAD_RAD][..]
        } else {
            &[0.0][..]
        };
        spread.iter().map(move |&a| {
            let (s, c) = a.sin_cos();
            let v = self.velocity;
            Self {
                velocity: Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y),
                ..*self
            }
        })
    }
}

/// The direction of every step of a laser, computed once: the two passes over each scan
/// below would otherwise take a `sin_cos` per beam, most of their cost.
#[derive(Clone, Debug)]
pub struct Beams {
    directions: BeamDirections,
}

impl Beams {
    /// The directions of `spec`'s steps.
    pub fn new(spec: &LaserSpec) -> Self {
        Self {
            directions: BeamDirections::new(spec),
        }
    }

    /// The returns of `scan` as ((sin, cos) of their step's angle, range m), in scan order:
    /// [`odoless_robot::Scan::returns`] with the directions read from the table.
    pub fn directed_ranges<'a>(
        &'a self,
        scan: &'a Scan,
        spec: &'a LaserSpec,
    ) -> impl Iterator<Item = ((f64, f64), f64)> + 'a {
        self.indexed(scan, spec).map(|(_, sc, r)| (sc, r))
    }

    /// The returns of `scan`: (index in `ranges_mm`, point in the sensor frame).
    fn returns<'a>(
        &'a self,
        scan: &'a Scan,
        spec: &'a LaserSpec,
    ) -> impl Iterator<Item = (usize, f64, Point2<f64>)> + 'a {
        self.indexed(scan, spec)
            .map(|(i, (s, c), r)| (i, r, Point2::new(r * c, r * s)))
    }

    /// The returns of `scan`: (index in `ranges_mm`, (sin, cos) of the step's angle, range m).
    fn indexed<'a>(
        &'a self,
        scan: &'a Scan,
        spec: &'a LaserSpec,
    ) -> impl Iterator<Item = (usize, (f64, f64), f64)> + 'a {
        scan.ranges_mm
            .iter()
            .enumerate()
            .filter(move |(_, mm)| **mm >= spec.dmin_mm)
            .map(move |(i, mm)| {
                let sc = self.directions.of(spec, scan.step(i));
                (i, sc, f64::from(*mm) / 1000.0)
            })
    }
}

/// Where the returns of a scan are looked for movers.
pub struct Background<'a> {
    /// The SLAM's map (local frame).
    pub map: &'a Map,
    /// Its score grid: no mapped obstacle's kernel may reach a mover's return.
    pub grid: &'a ScoreGrid,
    /// A cell seen free at least this much (log-odds) is free.
    pub free_log_odds: f32,
    /// The static occupancy matrix (navigation frame): a mover's return lies outside every
    /// mapped obstacle's safety zone, so that the noise of a wall's returns (25 mm on a
    /// noisy laser) never makes one.
    pub occupancy: &'a Occupancy,
    /// The navigation frame from the local one.
    pub frame: Pose2,
}

/// The returns of `scan` taken at `pose` (the SLAM's local frame), within `max_range_m`,
/// that land in a cell the map has seen free, no mapped obstacle's score kernel reaches and
/// that is free in the occupancy matrix; local frame, in beam order.
pub fn moving_returns(
    scan: &Scan,
    spec: &LaserSpec,
    beams: &Beams,
    pose: &Pose2,
    background: &Background<'_>,
    max_range_m: f64,
) -> Vec<Point2<f64>> {
    let b = background;
    beams
        .returns(scan, spec)
        .filter(|(_, r, _)| *r <= max_range_m)
        .filter_map(|(_, _, q)| {
            let p = pose.transform_point(&q);
            // Most returns are on mapped walls: the kernel test, first, turns them down.
            let moving = b.grid.value(b.grid.geometry().cell_of(p)) == 0
                && b.map.value(b.map.geometry().cell_of(p)) <= b.free_log_odds
                && b.occupancy.point_free(b.frame.transform_point(&p));
            moving.then_some(p)
        })
        .collect()
}

/// A copy of `scan` without the beams that end within `margin_m` of a tracked mover's body
/// where it is predicted at the scan (seen from `pose`, the predicted local pose); `None` when
/// no beam does.
pub fn without_movers(
    scan: &Scan,
    spec: &LaserSpec,
    beams: &Beams,
    pose: &Pose2,
    movers: &[Mover],
    margin_m: f64,
) -> Option<Scan> {
    if movers.is_empty() {
        return None;
    }
    // A beam can end on a mover only at about the mover's distance from the laser.
    let here = pose.position();
    let bands: Vec<(f64, f64)> = movers
        .iter()
        .map(|m| {
            let (d, reach) = ((m.position - here).norm(), m.radius_m + margin_m);
            (d - reach, d + reach)
        })
        .collect();
    let mut masked: Option<Scan> = None;
    for (i, r, q) in beams.returns(scan, spec) {
        if !bands.iter().any(|(lo, hi)| (*lo..=*hi).contains(&r)) {
            continue;
        }
        let p = pose.transform_point(&q);
        if movers
            .iter()
            .any(|m| (p - m.position).norm() <= m.radius_m + margin_m)
        {
            // An error code (below the sensor's minimum range): not a return.
            masked.get_or_insert_with(|| scan.clone()).ranges_mm[i] = 0;
        }
    }
    masked
}

/// What the movers' predicted motion does to the robot's plan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Conflict {
    /// A mover will cross the path ahead, `in_s` from now, but not reach the robot where it
    /// stands: wait for it.
    Ahead {
        /// When, s from now.
        in_s: f64,
    },
    /// A mover will come within reach of the robot where it stands: get out of its way.
    Here {
        /// When, s from now.
        in_s: f64,
    },
}

/// Checks the robot driving `path` from `here` at `speed_mps` against `movers` over
/// `horizon_s` (every 0.1 s): a conflict is a mover's body within `reach_m` of the robot's
/// centre plus the mover's radius.
pub fn conflict(
    path: &[Point2<f64>],
    here: Point2<f64>,
    speed_mps: f64,
    movers: &[Mover],
    horizon_s: f64,
    reach_m: f64,
) -> Option<Conflict> {
    if movers.is_empty() {
        return None;
    }
    let steps = (horizon_s / PREDICTION_STEP_S).ceil().max(0.0) as u32;
    let route = route_from(path, here);
    let mut ahead = None;
    for k in 0..=steps {
        let t = f64::from(k) * PREDICTION_STEP_S;
        let robot = point_along(&route, speed_mps * t);
        for m in movers {
            let p = m.at(t);
            let reach = reach_m + m.radius_m;
            if (p - here).norm() < reach {
                return Some(Conflict::Here { in_s: t });
            }
            if ahead.is_none() && (p - robot).norm() < reach {
                ahead = Some(Conflict::Ahead { in_s: t });
            }
        }
    }
    ahead
}

/// Whether one of `movers` comes within `reach_m` (plus its radius) of `here` over the next
/// `horizon_s` (every 0.1 s): it will reach a robot that stands there.
pub fn reaches(movers: &[Mover], here: Point2<f64>, horizon_s: f64, reach_m: f64) -> bool {
    let steps = (horizon_s / PREDICTION_STEP_S).ceil().max(0.0) as u32;
    movers.iter().any(|m| {
        (0..=steps)
            .any(|k| (m.at(f64::from(k) * PREDICTION_STEP_S) - here).norm() < reach_m + m.radius_m)
    })
}

/// Whether one of `movers`, tracked for at least `min_tracked_s`, walks straight at `here`
/// (its velocity within 15° of the line to it) and reaches it within `horizon_s` (see
/// [`reaches`]): one coming head-on, which waiting cannot let pass. A mover that crosses
/// nearby is waited for instead (a young track's velocity is too rough to tell the two
/// apart: 20° off on the crossing movers one second in).
pub fn heading_for(
    movers: &[Mover],
    here: Point2<f64>,
    horizon_s: f64,
    reach_m: f64,
    min_tracked_s: f64,
) -> bool {
    let cos_max = 15f64.to_radians().cos();
    movers
        .iter()
        .filter(|m| m.tracked_s >= min_tracked_s)
        .any(|m| {
            let to = here - m.position;
            let v = m.velocity;
            v.norm() > 1e-3
                && v.dot(&to) >= cos_max * v.norm() * to.norm()
                && reaches(std::slice::from_ref(m), here, horizon_s, reach_m)
        })
}

/// `here`, then the path from the point after the segment nearest to `here`.
fn route_from(path: &[Point2<f64>], here: Point2<f64>) -> Vec<Point2<f64>> {
    let nearest = path
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i, distance_to_segment(here, w[0], w[1])))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(i, _)| i + 1);
    std::iter::once(here)
        .chain(path.iter().skip(nearest).copied())
        .collect()
}

fn distance_to_segment(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// The point `s_m` along `route` (its end beyond it).
fn point_along(route: &[Point2<f64>], mut s_m: f64) -> Point2<f64> {
    for w in route.windows(2) {
        let d = (w[1] - w[0]).norm();
        if s_m <= d {
            return w[0] + (w[1] - w[0]) * (s_m / d.max(1e-12));
        }
        s_m -= d;
    }
    route.last().copied().unwrap_or(Point2::origin())
}

/// How the robot moves when it steps out of a mover's way (see [`escape_point`]).
#[derive(Clone, Copy, Debug)]
pub struct Escape {
    /// Look this far ahead for the movers' bodies, s.
    pub horizon_s: f64,
    /// Room wanted between the robot's centre and a mover's body, m.
    pub reach_m: f64,
    /// Room below which the robot's body would touch a mover's, m (the footprint's
    /// circumscribed radius and a little): a way out with less is no way out.
    pub contact_m: f64,
    /// The farthest point tried, m.
    pub max_m: f64,
    /// The speed assumed on the way there, m/s.
    pub speed_mps: f64,
    /// The speed of backing straight out, m/s (no turn first).
    pub reverse_speed_mps: f64,
    /// The turn rate assumed before it sets off, rad/s.
    pub turn_rate_radps: f64,
}

/// A way out of a mover's path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EscapeMove {
    /// Where to.
    pub to: Point2<f64>,
    /// Straight back, without turning: the laser cannot see behind, but the robot came that way.
    pub reverse: bool,
}

/// Where the robot at `here`, heading `heading_rad`, can step out of the way of `movers` that
/// will reach it. Tried: rings 0.15 m apart out to `max_m`, every 15° (turning to face the
/// point first), and straight back; each reachable in a straight line through free space
/// (`is_free`, sampled every 2 cm). Each is worth the least room it leaves between the robot's
/// centre and a mover's body while it turns on the spot, on its way (at `speed_mps`, or
/// `reverse_speed_mps` backwards) and there until `horizon_s` after it has arrived, whichever
/// way a young track may be walking; room beyond `reach_m` counts as `reach_m`, and among
/// equals the cheapest wins (distance plus 0.15 m per rad of turn). A mover seen late leaves
/// less than `reach_m` everywhere: the way that keeps the most room is taken, unless it would
/// still touch (less than `contact_m`). `None` when there is no such way.
pub fn escape_point(
    here: Point2<f64>,
    heading_rad: f64,
    movers: &[Mover],
    e: &Escape,
    is_free: impl Fn(Point2<f64>) -> bool,
) -> Option<EscapeMove> {
    const RING_M: f64 = 0.15;
    const DIRECTIONS: u32 = 24;
    const TURN_COST_M_PER_RAD: f64 = 0.15;
    // The least room to any mover while it turns where it stands, on its way and until
    // `horizon_s` after it has arrived (capped at `reach_m`).
    let room = |p: Point2<f64>, turn_s: f64, speed_mps: f64| {
        let drive_s = (p - here).norm() / speed_mps.max(1e-3);
        let end_s = turn_s + drive_s + e.horizon_s;
        let steps = (end_s / PREDICTION_STEP_S).ceil() as u32;
        let mut least = e.reach_m;
        for m in movers.iter().flat_map(Mover::possible) {
            for k in 0..=steps {
                let t = f64::from(k) * PREDICTION_STEP_S;
                let u = ((t - turn_s).max(0.0) / drive_s.max(1e-9)).min(1.0);
                let robot = here + (p - here) * u;
                least = least.min((m.at(t) - robot).norm() - m.radius_m);
                if least < e.contact_m {
                    return least;
                }
            }
        }
        least
    };
    let reachable = |p: Point2<f64>| {
        let d = (p - here).norm();
        let n = (d / 0.02).ceil().max(1.0) as u32;
        (1..=n).all(|i| is_free(here + (p - here) * (f64::from(i) / f64::from(n))))
    };
    let rings = (e.max_m / RING_M).floor().max(0.0) as u32;
    let step = std::f64::consts::TAU / f64::from(DIRECTIONS);
    // (room, cost, move): the most room first, then the least cost.
    let mut best: Option<(f64, f64, EscapeMove)> = None;
    let mut consider = |to: Point2<f64>, turn_rad: f64, reverse: bool| {
        let cost = (to - here).norm() + TURN_COST_M_PER_RAD * turn_rad;
        if best.is_some_and(|(r, c, _)| r >= e.reach_m && c <= cost) || !reachable(to) {
            return;
        }
        let (turn_s, speed) = if reverse {
            (0.0, e.reverse_speed_mps)
        } else {
            (turn_rad / e.turn_rate_radps.max(1e-3), e.speed_mps)
        };
        let r = room(to, turn_s, speed);
        if r < e.contact_m {
            return;
        }
        let better = best.is_none_or(|(br, bc, _)| r > br + 1e-9 || (r >= br - 1e-9 && cost < bc));
        if better {
            best = Some((r, cost, EscapeMove { to, reverse }));
        }
    };
    for ring in 1..=rings {
        let r = f64::from(ring) * RING_M;
        for j in 0..DIRECTIONS {
            let a = heading_rad + step * f64::from(j);
            let p = here + Vector2::new(a.cos(), a.sin()) * r;
            // The turn to face it, either way round.
            consider(p, step * f64::from(j.min(DIRECTIONS - j)), false);
        }
        if e.reverse_speed_mps > 0.0 {
            let back = here - Vector2::new(heading_rad.cos(), heading_rad.sin()) * r;
            consider(back, 0.0, true);
        }
    }
    best.map(|(_, _, m)| m)
}

/// Points that cover each mover's body (a disc of its radius) where it is predicted over the
/// next `horizon_s`: what a plan around the movers adds to its matrix.
pub fn swept_points(movers: &[Mover], horizon_s: f64) -> Vec<Point2<f64>> {
    let steps = (horizon_s / PREDICTION_STEP_S).ceil().max(0.0) as u32;
    let mut out = Vec::new();
    for m in movers {
        for k in 0..=steps {
            let c = m.at(f64::from(k) * PREDICTION_STEP_S);
            out.push(c);
            for j in 0..8 {
                let a = f64::from(j) * std::f64::consts::FRAC_PI_4;
                out.push(c + Vector2::new(a.cos(), a.sin()) * m.radius_m);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mover(x: f64, y: f64, vx: f64, vy: f64) -> Mover {
        Mover {
            position: Point2::new(x, y),
            velocity: Vector2::new(vx, vy),
            radius_m: 0.08,
            tracked_s: 10.0,
        }
    }

    /// The robot drives east along y = 0 at 0.3 m/s. A mover walking north across x = 1 m
    /// reaches the path ahead but never the robot where it stands: wait. One walking west
    /// along the path towards the robot reaches it within the horizon. One walking away, or
    /// far to the side, is no conflict.
    #[test]
    fn conflicts_ahead_and_here() {
        let path = [Point2::new(0.0, 0.0), Point2::new(3.0, 0.0)];
        let here = Point2::new(0.0, 0.0);
        let check = |m: Mover| conflict(&path, here, 0.3, &[m], 2.0, 0.2);
        assert!(matches!(
            check(mover(0.6, -0.5, 0.0, 0.3)),
            Some(Conflict::Ahead { .. })
        ));
        assert!(matches!(
            check(mover(0.7, 0.0, -0.3, 0.0)),
            Some(Conflict::Here { .. })
        ));
        assert_eq!(check(mover(1.5, 0.0, 0.5, 0.0)), None);
        assert_eq!(check(mover(1.0, 1.0, 0.0, 0.0)), None);
        // Head-on, the one walking at the robot; the one crossing close by is not.
        assert!(heading_for(
            &[mover(0.7, 0.0, -0.3, 0.0)],
            here,
            2.0,
            0.2,
            1.0
        ));
        assert!(!heading_for(
            &[mover(0.3, -0.5, 0.0, 0.3)],
            here,
            2.0,
            0.3,
            1.0
        ));
        assert!(reaches(&[mover(0.3, -0.5, 0.0, 0.3)], here, 2.0, 0.3));
    }

    fn escape(reverse_speed_mps: f64) -> Escape {
        Escape {
            horizon_s: 5.0,
            reach_m: 0.26,
            contact_m: 0.15,
            max_m: 0.8,
            speed_mps: 0.15,
            reverse_speed_mps,
            turn_rate_radps: 1.0,
        }
    }

    /// A mover walking west along y = 0 towards the robot at the origin: the robot steps
    /// aside, off the mover's lane and clear of its body; with a wall along y = 0.3 on its left
    /// it steps to the right; boxed in, there is nowhere to go.
    #[test]
    fn the_escape_point_leaves_the_movers_lane() {
        let here = Point2::new(0.0, 0.0);
        let m = [mover(1.5, 0.0, -0.2, 0.0)];
        let e = escape(0.0);
        let reach = e.reach_m;
        let p = escape_point(here, 0.0, &m, &e, |_| true).unwrap();
        assert!(!p.reverse);
        assert!(p.to.y.abs() >= reach + 0.08 - 1e-9, "{p:?}");
        assert!((p.to - here).norm() <= 0.8 + 1e-9);
        let walled = escape_point(here, 0.0, &m, &e, |q| q.y < 0.3).unwrap();
        assert!(walled.to.y < -(reach + 0.08 - 1e-9), "{walled:?}");
        assert_eq!(
            escape_point(here, 0.0, &m, &e, |q| q.coords.norm() < 0.2),
            None
        );
        // Too slow to get out of the way of a fast one: stay (and be struck standing).
        let fast = [mover(0.6, 0.0, -1.0, 0.0)];
        assert_eq!(escape_point(here, 0.0, &fast, &e, |_| true), None);
    }

    /// A mover seen late, crossing 0.1 m ahead of the robot (heading east) at right angles:
    /// there is no time to turn and leave its lane with room to spare, so the robot backs
    /// straight out of it, where it came from; and a young track's direction may be 20° off,
    /// so the way out is clear of those directions too.
    #[test]
    fn a_mover_seen_late_is_backed_away_from() {
        let here = Point2::new(0.0, 0.0);
        let mut m = mover(0.1, -0.5, 0.0, 0.15);
        m.tracked_s = 0.5;
        let p = escape_point(here, 0.0, &[m], &escape(0.15), |_| true).unwrap();
        assert!(p.reverse, "{p:?}");
        assert!(p.to.x < -0.2 && p.to.y.abs() < 1e-9, "{p:?}");
        // Without backing out there is still a way: the one that keeps the most room, and it
        // leaves the lane backwards too (away from where the mover walks).
        let q = escape_point(here, 0.0, &[m], &escape(0.0), |_| true);
        assert!(q.is_none_or(|q| q.to.x < 0.0), "{q:?}");
    }
}

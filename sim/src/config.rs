//! What a simulated world, robot and laser are made of: the parts of a scenario file the
//! simulator reads. Every struct rejects unknown keys so a typo in a scenario is an error.

use odoless_robot::LaserSpec;
use serde::{Deserialize, Serialize};

/// The arena: a walled rectangle with static objects inside.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// The walls (required: `[world.arena]`, whose keys all have defaults). The inner
    /// lower-left corner is the world origin.
    pub arena: ArenaConfig,
    /// Static objects (boxes, cylinders, polygons), world coordinates.
    #[serde(default)]
    pub objects: Vec<ObjectConfig>,
    /// Moving obstacles: cylinders on a path (kinematic bodies).
    #[serde(default)]
    pub movers: Vec<MoverConfig>,
}

/// A cylinder moving at constant speed along a polyline (a person, another robot), standing
/// at waypoints for a while if asked (a person who stops in a doorway), and present only
/// between `appear_s` and `disappear_s` (someone who comes in through a door and leaves). It
/// is a kinematic body: it pushes the robot aside and the laser sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoverConfig {
    /// Radius, metres.
    pub radius_m: f64,
    /// The path, metres; the mover starts at the first point.
    pub waypoints_m: Vec<[f64; 2]>,
    /// Speed along the path, m/s.
    pub speed_mps: f64,
    /// Time before it starts moving, seconds. Default 0.
    #[serde(default)]
    pub start_delay_s: f64,
    /// After the last waypoint: walk the path back (true) or stop there (false). Default false.
    #[serde(default)]
    pub back_and_forth: bool,
    /// How long it stands at each waypoint, seconds, one per waypoint (at the first one after
    /// `start_delay_s`; walking back, at each one again). Default: none.
    #[serde(default)]
    pub waits_s: Vec<f64>,
    /// When it enters the world, seconds; before that it is nowhere (no collider, no
    /// returns). Its path's clock starts at 0 all the same. Default 0.
    #[serde(default)]
    pub appear_s: f64,
    /// When it leaves the world for good, seconds. Default: never.
    #[serde(default)]
    pub disappear_s: Option<f64>,
    /// How strongly it returns the laser, relative to a painted wall (at most
    /// [`MAX_REFLECTIVITY`]). Default 1.
    #[serde(default = "one", deserialize_with = "reflectivity")]
    pub reflectivity: f64,
}

impl MoverConfig {
    /// Whether the mover is in the world at simulated time `t_s`.
    pub fn present_at(&self, t_s: f64) -> bool {
        t_s >= self.appear_s && self.disappear_s.is_none_or(|end| t_s < end)
    }

    /// Where the `index`-th mover's body is at `t_s`: on its path when present, else parked
    /// far outside any world (beyond every laser's range, apart from the other movers).
    pub fn place_at(&self, index: usize, t_s: f64) -> [f64; 2] {
        if self.present_at(t_s) {
            self.position_at(t_s)
        } else {
            [-1.0e4 - 10.0 * index as f64, -1.0e4]
        }
    }

    /// The mover's position on its path at simulated time `t_s` (where it would be if present).
    pub fn position_at(&self, t_s: f64) -> [f64; 2] {
        let w = &self.waypoints_m;
        let Some(first) = w.first() else {
            return [0.0, 0.0];
        };
        // The path as a timeline: a wait at each waypoint, then the leg to the next; walking
        // back, the legs reversed with the waits at the inner waypoints again.
        let wait = |i: usize| self.waits_s.get(i).copied().unwrap_or(0.0).max(0.0);
        let mut steps: Vec<(usize, usize, f64)> = Vec::new(); // (from, to, seconds)
        let leg_s = |a: usize, b: usize| {
            let (p, q) = (w[a], w[b]);
            if self.speed_mps > 0.0 {
                (q[0] - p[0]).hypot(q[1] - p[1]) / self.speed_mps
            } else {
                0.0
            }
        };
        for i in 0..w.len() {
            steps.push((i, i, wait(i)));
            if i + 1 < w.len() {
                steps.push((i, i + 1, leg_s(i, i + 1)));
            }
        }
        if self.back_and_forth && w.len() > 1 {
            for i in (0..w.len() - 1).rev() {
                steps.push((i + 1, i, leg_s(i + 1, i)));
                if i > 0 {
                    steps.push((i, i, wait(i)));
                }
            }
        }
        let total: f64 = steps.iter().map(|s| s.2).sum();
        if total <= 0.0 || self.speed_mps <= 0.0 {
            return *first;
        }
        let mut t = (t_s - self.start_delay_s).max(0.0);
        if self.back_and_forth {
            t %= total;
        }
        for &(a, b, dur) in &steps {
            if t <= dur {
                let u = if dur > 0.0 { t / dur } else { 0.0 };
                let (p, q) = (w[a], w[b]);
                return [p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1])];
            }
            t -= dur;
        }
        // Past the end of a one-way path: it stays at the last waypoint.
        *w.last().unwrap_or(first)
    }
}

/// A rectangle of walls around `[0, width_m] × [0, height_m]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArenaConfig {
    /// Inner width (x), metres. Default 2.0 (the paper's arena).
    pub width_m: f64,
    /// Inner height (y), metres. Default 2.0.
    pub height_m: f64,
    /// Wall thickness, metres, outside the inner rectangle. Default 0.05.
    pub wall_thickness_m: f64,
    /// How strongly the walls return the laser, relative to a painted wall (at most
    /// [`MAX_REFLECTIVITY`]). Default 1.
    #[serde(deserialize_with = "reflectivity")]
    pub reflectivity: f64,
}

impl Default for ArenaConfig {
    fn default() -> Self {
        Self {
            width_m: 2.0,
            height_m: 2.0,
            wall_thickness_m: 0.05,
            reflectivity: 1.0,
        }
    }
}

/// The largest reflectivity a scenario may give: a retro-reflector returns about five times
/// what a painted wall does at the UTM-30LX (the recorded real scan's brightest return, 16219,
/// beside its walls' ≈ 3000), so 20 leaves room without admitting nonsense.
pub const MAX_REFLECTIVITY: f64 = 20.0;

/// Reads a `reflectivity` key: how strongly a surface returns the laser relative to the
/// surfaces of the recorded real UTM-30LX scan (painted walls and furniture: 1). The
/// intensity is proportional to it. It must lie in (0, [`MAX_REFLECTIVITY`]]; anything else
/// is an error at the key's line.
fn reflectivity<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    /// Names the key in a type error too: inside an object (an internally tagged enum) the
    /// error's position is the object's table, so the message has to say which key.
    struct Visitor;
    impl serde::de::Visitor<'_> for Visitor {
        type Value = f64;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "a reflectivity: a number in (0, {MAX_REFLECTIVITY}]")
        }
        fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<f64, E> {
            check_reflectivity(v).map_err(E::custom)?;
            Ok(v)
        }
        fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<f64, E> {
            self.visit_f64(v as f64)
        }
        fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<f64, E> {
            self.visit_f64(v as f64)
        }
    }
    d.deserialize_f64(Visitor)
}

fn check_reflectivity(v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 && v <= MAX_REFLECTIVITY {
        Ok(())
    } else {
        Err(format!(
            "reflectivity must lie in (0, {MAX_REFLECTIVITY}] (1 = a painted wall), got {v}"
        ))
    }
}

fn one() -> f64 {
    1.0
}

/// A static object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObjectConfig {
    /// A rectangle centred at `center_m`, `size_m = [width, height]`, rotated by `angle_deg`.
    Box {
        /// Centre, metres.
        center_m: [f64; 2],
        /// Full width and height, metres.
        size_m: [f64; 2],
        /// Rotation, degrees counter-clockwise. Default 0.
        #[serde(default)]
        angle_deg: f64,
        /// How strongly it returns the laser, relative to a painted wall (at most
        /// [`MAX_REFLECTIVITY`]). Default 1.
        #[serde(default = "one", deserialize_with = "reflectivity")]
        reflectivity: f64,
    },
    /// A circle (an upright cylinder seen from above).
    Cylinder {
        /// Centre, metres.
        center_m: [f64; 2],
        /// Radius, metres.
        radius_m: f64,
        /// How strongly it returns the laser, relative to a painted wall (at most
        /// [`MAX_REFLECTIVITY`]). Default 1.
        #[serde(default = "one", deserialize_with = "reflectivity")]
        reflectivity: f64,
    },
    /// A polygon, convex or not (an L-shaped wall, a U of shelves), its vertices in order
    /// round the outline; an outline that crosses itself is an error.
    Polygon {
        /// Vertices, metres.
        points_m: Vec<[f64; 2]>,
        /// How strongly it returns the laser, relative to a painted wall (at most
        /// [`MAX_REFLECTIVITY`]). Default 1.
        #[serde(default = "one", deserialize_with = "reflectivity")]
        reflectivity: f64,
    },
}

impl ObjectConfig {
    /// How strongly the object returns the laser (1 = a painted wall).
    pub fn reflectivity(&self) -> f64 {
        match self {
            ObjectConfig::Box { reflectivity, .. }
            | ObjectConfig::Cylinder { reflectivity, .. }
            | ObjectConfig::Polygon { reflectivity, .. } => *reflectivity,
        }
    }
}

/// The skid-steer robot (Mandow et al. 2007).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Start pose `[x_m, y_m, heading_deg]` of the robot centre (= the laser). Default
    /// `[1.0, 0.15, 90]`: the bottom centre of the paper's arena, facing into it.
    pub start: [f64; 3],
    /// Footprint `[length along heading, width]`, metres. Default `[0.20, 0.16]`.
    pub footprint_m: [f64; 2],
    /// Distance between the left and right wheel centre lines, metres. Default 0.14.
    pub track_m: f64,
    /// Distance between the front and rear axles, metres (places the four wheels). Default 0.12.
    pub wheelbase_m: f64,
    /// Skid-steer slip factor χ ≥ 1 in ω = (v_r − v_l)/(χ·track). Default 1.5.
    pub slip: f64,
    /// Wheel speed limit, m/s. Default 0.5.
    pub max_wheel_speed_mps: f64,
    /// Wheel acceleration limit, m/s². Default 2.0.
    pub max_wheel_accel_mps2: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            start: [1.0, 0.15, 90.0],
            footprint_m: [0.20, 0.16],
            track_m: 0.14,
            wheelbase_m: 0.12,
            slip: 1.5,
            max_wheel_speed_mps: 0.5,
            max_wheel_accel_mps2: 2.0,
        }
    }
}

/// The simulated UTM-30LX: its `PP` parameters and its error model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaserConfig {
    /// Geometry and timing (the `PP` values). Default: the UTM-30LX.
    pub spec: LaserSpec,
    /// Largest range that returns an echo, metres (the UTM-30LX is specified to 30 m).
    /// Default 30.
    pub max_range_m: f64,
    /// Range noise floor σ at short range and normal incidence, mm. Default 10
    /// (the paper's Fig. 2).
    pub sigma_min_mm: f64,
    /// Growth of σ with range, mm per metre (Pomerleau et al. 2012: 0.6). Default 0.6.
    pub sigma_per_m_mm: f64,
    /// Range-independent part of the range-proportional σ, mm (Pomerleau: 1.5). Default 1.5.
    pub sigma_offset_mm: f64,
    /// Widening of σ at oblique incidence: σ ·= 1 + gain·(1/cos θ − 1). Default 0.5.
    pub incidence_gain: f64,
    /// Beyond this incidence angle the beam returns nothing (code 1), degrees. Default 85.
    pub grazing_limit_deg: f64,
    /// Incidence above which a return is labelled `Noisy`, degrees. Default 60.
    pub noisy_incidence_deg: f64,
    /// Beam divergence (footprint width per metre of range), milliradians. Default 1.2.
    pub beam_divergence_mrad: f64,
    /// Probability that a beam whose footprint straddles a depth discontinuity returns a mixed
    /// range between the near and the far surface. Default 1.0: with the 1.2 mrad footprint
    /// that puts one at about 18 % of the depth jumps, within the 15-46 % of the real scanners
    /// that `odoless sim calibrate` measures (at 0.7 it was 13 %, below all of them).
    pub mixed_pixel_rate: f64,
    /// Smallest depth difference inside a footprint that makes a mixed pixel, metres.
    /// Default 0.05.
    pub mixed_pixel_min_jump_m: f64,
    /// Probability that a beam returns nothing at random (code 3, a dropout). Default 0.002.
    pub dropout_rate: f64,
    /// Intensity (`ME`) of a reflectivity-1 surface at 1 m and normal incidence. Default 3200
    /// (fitted to the recorded real UTM-30LX scan; see the README's intensity section).
    pub intensity_at_1m: f64,
    /// The intensity falls as range^−p: this is p. Default 0.32 (fitted).
    pub intensity_range_exponent: f64,
    /// The intensity falls as cos(incidence)^q: this is q. Default 0.23 (fitted).
    pub intensity_incidence_exponent: f64,
    /// Relative σ of the intensity noise, drawn from its own seeded stream (so intensities never
    /// change the ranges). Default 0.0073 (fitted).
    pub intensity_noise: f64,
    /// Turns all noise, mixed pixels and dropouts off (ranges still quantised to mm).
    /// Default false.
    pub noise_free: bool,
}

impl Default for LaserConfig {
    fn default() -> Self {
        Self {
            spec: LaserSpec::utm_30lx(),
            max_range_m: 30.0,
            sigma_min_mm: 10.0,
            sigma_per_m_mm: 0.6,
            sigma_offset_mm: 1.5,
            incidence_gain: 0.5,
            grazing_limit_deg: 85.0,
            noisy_incidence_deg: 60.0,
            beam_divergence_mrad: 1.2,
            mixed_pixel_rate: 1.0,
            mixed_pixel_min_jump_m: 0.05,
            dropout_rate: 0.002,
            intensity_at_1m: 3200.0,
            intensity_range_exponent: 0.32,
            intensity_incidence_exponent: 0.23,
            intensity_noise: 0.0073,
            noise_free: false,
        }
    }
}

/// Physics settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Physics steps per second. Default 200 (five steps per 25 ms scan).
    pub rate_hz: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self { rate_hz: 200.0 }
    }
}

/// Everything the simulator needs.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct SimConfig {
    /// The world.
    pub world: WorldConfig,
    /// The robot.
    pub robot: RobotConfig,
    /// The laser.
    pub laser: LaserConfig,
    /// The physics.
    pub physics: PhysicsConfig,
}

fn positive(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} must be a positive number, got {v}"))
    }
}

fn probability(name: &str, v: f64) -> Result<(), String> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(format!("{name} must lie in [0, 1], got {v}"))
    }
}

impl SimConfig {
    /// Rejects values no robot or world can have, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let a = &self.world.arena;
        positive("world.arena.width_m", a.width_m)?;
        let reflectivities = std::iter::once(("world.arena".to_string(), a.reflectivity))
            .chain(
                self.world
                    .objects
                    .iter()
                    .enumerate()
                    .map(|(i, o)| (format!("world.objects[{i}]"), o.reflectivity())),
            )
            .chain(
                self.world
                    .movers
                    .iter()
                    .enumerate()
                    .map(|(i, m)| (format!("world.movers[{i}]"), m.reflectivity)),
            );
        for (key, v) in reflectivities {
            check_reflectivity(v).map_err(|e| format!("{key}.{e}"))?;
        }
        positive("world.arena.height_m", a.height_m)?;
        positive("world.arena.wall_thickness_m", a.wall_thickness_m)?;
        for (i, o) in self.world.objects.iter().enumerate() {
            match o {
                ObjectConfig::Box { size_m, .. } => {
                    positive(&format!("world.objects[{i}].size_m[0]"), size_m[0])?;
                    positive(&format!("world.objects[{i}].size_m[1]"), size_m[1])?;
                }
                ObjectConfig::Cylinder { radius_m, .. } => {
                    positive(&format!("world.objects[{i}].radius_m"), *radius_m)?;
                }
                ObjectConfig::Polygon { points_m, .. } => {
                    crate::polygon::check_simple(points_m)
                        .map_err(|why| format!("world.objects[{i}].points_m: the polygon {why}"))?;
                }
            }
        }
        for (i, m) in self.world.movers.iter().enumerate() {
            positive(&format!("world.movers[{i}].radius_m"), m.radius_m)?;
            if m.waypoints_m.is_empty() {
                return Err(format!(
                    "world.movers[{i}].waypoints_m needs at least one point"
                ));
            }
            if !(m.speed_mps.is_finite() && m.speed_mps >= 0.0) {
                return Err(format!("world.movers[{i}].speed_mps must not be negative"));
            }
            if !m.waits_s.is_empty() && m.waits_s.len() != m.waypoints_m.len() {
                return Err(format!(
                    "world.movers[{i}].waits_s needs one value per waypoint ({}), got {}",
                    m.waypoints_m.len(),
                    m.waits_s.len()
                ));
            }
            if let Some(bad) = m.waits_s.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
                return Err(format!(
                    "world.movers[{i}].waits_s must be finite and not negative, got {bad}"
                ));
            }
            if !(m.appear_s.is_finite() && m.appear_s >= 0.0) {
                return Err(format!(
                    "world.movers[{i}].appear_s must be finite and not negative, got {}",
                    m.appear_s
                ));
            }
            if let Some(end) = m.disappear_s
                && !(end.is_finite() && end > m.appear_s)
            {
                return Err(format!(
                    "world.movers[{i}].disappear_s ({end}) must come after appear_s ({})",
                    m.appear_s
                ));
            }
        }
        let r = &self.robot;
        positive("robot.footprint_m[0]", r.footprint_m[0])?;
        positive("robot.footprint_m[1]", r.footprint_m[1])?;
        positive("robot.track_m", r.track_m)?;
        positive("robot.wheelbase_m", r.wheelbase_m)?;
        positive("robot.max_wheel_speed_mps", r.max_wheel_speed_mps)?;
        positive("robot.max_wheel_accel_mps2", r.max_wheel_accel_mps2)?;
        if !(r.slip.is_finite() && r.slip >= 1.0) {
            return Err(format!("robot.slip must be ≥ 1, got {}", r.slip));
        }
        let l = &self.laser;
        // The spec's own messages say `laser.`; in a scenario its keys are under `laser.spec`.
        l.spec
            .validate()
            .map_err(|e| e.replace("laser.", "laser.spec."))?;
        positive("laser.max_range_m", l.max_range_m)?;
        positive("laser.sigma_min_mm", l.sigma_min_mm)?;
        if l.sigma_per_m_mm < 0.0 || l.sigma_offset_mm < 0.0 || l.incidence_gain < 0.0 {
            return Err(
                "laser.sigma_per_m_mm, sigma_offset_mm and incidence_gain must not be negative"
                    .into(),
            );
        }
        if !(0.0..90.0).contains(&l.grazing_limit_deg) {
            return Err(format!(
                "laser.grazing_limit_deg must lie in [0, 90), got {}",
                l.grazing_limit_deg
            ));
        }
        probability("laser.mixed_pixel_rate", l.mixed_pixel_rate)?;
        probability("laser.dropout_rate", l.dropout_rate)?;
        positive("laser.mixed_pixel_min_jump_m", l.mixed_pixel_min_jump_m)?;
        positive("laser.intensity_at_1m", l.intensity_at_1m)?;
        let intensity_shape = [
            l.intensity_range_exponent,
            l.intensity_incidence_exponent,
            l.intensity_noise,
        ];
        if !intensity_shape.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(
                "laser.intensity_range_exponent, intensity_incidence_exponent and \
                        intensity_noise must be finite and not negative"
                    .into(),
            );
        }
        if l.beam_divergence_mrad < 0.0 {
            return Err("laser.beam_divergence_mrad must not be negative".into());
        }
        positive("physics.rate_hz", self.physics.rate_hz)?;
        let per_scan = self.physics.rate_hz * l.spec.period_s();
        if per_scan < 1.0 {
            return Err(format!(
                "physics.rate_hz ({}) must give at least one physics step per scan period",
                self.physics.rate_hz
            ));
        }
        Ok(())
    }
}

//! The simulated robot: a rapier world, the skid-steer body and the laser on it.

use crate::SimError;
use crate::config::SimConfig;
use crate::laser::{ScanTruth, SimLaser};
use crate::raycast::SweepScene;
use crate::skid_steer::SkidSteer;
use crate::world::{build_movers, build_static_world, vec2};
use odoless_robot::{DeviceError, Drive, Laser, LaserSpec, Pose2, Scan, WheelCmd};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier2d::prelude::*;
use std::collections::BTreeSet;

/// Separation at or below which two colliders touch, m: rapier's allowed penetration (1 mm),
/// within which its solver keeps resting contacts.
const TOUCH_M: f32 = 1e-3;

/// A robot whose true wheel speeds are both below this stands still, m/s.
pub const STILL_MPS: f64 = 0.005;

/// Contacts between the robot and anything else.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ContactStats {
    /// Number of contacts that began (a collider that was not touching the robot and now is).
    pub events: u64,
    /// Of those, the ones that began while the robot stood still (its true wheel speeds below
    /// [`STILL_MPS`]): something struck it, which no planner can prevent.
    pub events_while_still: u64,
    /// Physics steps during which the robot touched something.
    pub steps_in_contact: u64,
    /// Whether the robot touches something now.
    pub touching: bool,
}

/// A simulated robot in a simulated world. Implements [`Laser`] (each `next_scan` advances the
/// physics by one scan period with the last wheel command) and [`Drive`].
///
/// Rapier's state is kept in one public [`PhysicsWorld`] so tools can reach in; the truth
/// (true pose, beam labels, contacts) is available from this type's own methods only, never
/// through the seam traits.
pub struct Sim {
    /// All rapier state.
    pub physics: PhysicsWorld,
    /// The robot's rigid body.
    pub robot_body: RigidBodyHandle,
    /// The robot's footprint collider.
    pub robot_collider: ColliderHandle,
    /// The fixed colliders: the four walls, then the objects in scenario order.
    pub static_colliders: Vec<ColliderHandle>,
    /// The moving obstacles' kinematic bodies, in scenario order.
    pub movers: Vec<RigidBodyHandle>,
    cfg: SimConfig,
    wheels: SkidSteer,
    cmd: WheelCmd,
    laser: SimLaser,
    time_s: f64,
    dt_s: f64,
    steps_per_scan: usize,
    touching: BTreeSet<(u32, u32)>,
    contacts: ContactStats,
    truth: ScanTruth,
}

impl Sim {
    /// Builds the world, places the robot at its start pose and seeds every random stream from
    /// `seed`. Fails when the config is invalid or the robot starts inside an obstacle.
    pub fn new(cfg: &SimConfig, seed: u64) -> Result<Self, SimError> {
        cfg.validate().map_err(SimError::Config)?;
        let mut physics = PhysicsWorld {
            gravity: Vector::ZERO,
            ..PhysicsWorld::default()
        };
        let period = cfg.laser.spec.period_s();
        let steps_per_scan = (period * cfg.physics.rate_hz).round().max(1.0) as usize;
        let dt_s = period / steps_per_scan as f64;
        physics.integration_parameters.dt = dt_s as f32;
        let static_colliders = build_static_world(&mut physics, &cfg.world)?;

        let r = &cfg.robot;
        let start = Pose2::new(r.start[0], r.start[1], r.start[2].to_radians());
        let body = RigidBodyBuilder::dynamic()
            .translation(vec2([start.x(), start.y()]))
            .rotation(start.theta() as f32)
            .can_sleep(false);
        let footprint =
            ColliderBuilder::cuboid(0.5 * r.footprint_m[0] as f32, 0.5 * r.footprint_m[1] as f32)
                .friction(0.3);
        let (robot_body, robot_collider) = physics.insert(body, footprint);

        let robot_shape = physics.colliders[robot_collider].shape();
        let robot_pose = *physics.colliders[robot_collider].position();
        for h in &static_colliders {
            let c = &physics.colliders[*h];
            let overlaps = parry2d::query::intersection_test(
                c.position(),
                c.shape(),
                &robot_pose,
                robot_shape,
            )
            .map_or(true, |i| i.intersecting);
            if overlaps {
                return Err(SimError::StartBlocked {
                    pose: start.to_string(),
                });
            }
        }
        let movers = build_movers(&mut physics, &cfg.world);
        physics.detect_collisions(&(), &());

        let laser_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6c61_7365_725f_7631);
        Ok(Self {
            physics,
            robot_body,
            robot_collider,
            static_colliders,
            movers,
            wheels: SkidSteer::new(&cfg.robot),
            cmd: WheelCmd::STOP,
            laser: SimLaser::new(&cfg.laser, laser_rng),
            time_s: 0.0,
            dt_s,
            steps_per_scan,
            touching: BTreeSet::new(),
            contacts: ContactStats::default(),
            truth: ScanTruth::default(),
            cfg: cfg.clone(),
        })
    }

    /// The configuration the simulation was built from.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Simulated time, seconds.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Physics step, seconds.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The true pose of the robot centre (= the laser), now.
    pub fn true_pose(&self) -> Pose2 {
        let p = self.physics.bodies[self.robot_body].position();
        Pose2::new(
            f64::from(p.translation.x),
            f64::from(p.translation.y),
            f64::from(p.rotation.angle()),
        )
    }

    /// The true wheel speeds now, m/s (after the speed and acceleration limits).
    pub fn wheel_speeds(&self) -> WheelCmd {
        WheelCmd::new(self.wheels.left_mps, self.wheels.right_mps)
    }

    /// The last wheel command.
    pub fn last_command(&self) -> WheelCmd {
        self.cmd
    }

    /// Contacts so far.
    pub fn contacts(&self) -> ContactStats {
        self.contacts
    }

    /// Smallest distance between the robot's footprint and any other collider (walls, objects,
    /// moving obstacles) now, metres; 0 when touching.
    pub fn clearance_m(&self) -> f64 {
        let me = &self.physics.colliders[self.robot_collider];
        self.physics
            .colliders
            .iter()
            .filter(|(h, _)| *h != self.robot_collider)
            .filter_map(|(_, c)| {
                parry2d::query::distance(me.position(), me.shape(), c.position(), c.shape()).ok()
            })
            .map(|d| f64::from(d.distance))
            .fold(f64::INFINITY, f64::min)
    }

    /// Positions of the moving obstacles now, metres, in the scenario's order; `None` for one
    /// that is not in the world at the moment (see `appear_s`, `disappear_s`).
    pub fn mover_positions(&self) -> Vec<Option<[f64; 2]>> {
        self.cfg
            .world
            .movers
            .iter()
            .zip(&self.movers)
            .map(|(m, h)| {
                let t = self.physics.bodies[*h].translation();
                m.present_at(self.time_s)
                    .then(|| [f64::from(t.x), f64::from(t.y)])
            })
            .collect()
    }

    /// Whether the world point `p_m` lies inside a wall or a static object (for pictures).
    pub fn obstacle_at(&self, p_m: [f64; 2]) -> bool {
        let p = vec2(p_m);
        self.static_colliders.iter().any(|h| {
            let c = &self.physics.colliders[*h];
            c.shape().contains_point(c.position(), p)
        })
    }

    /// The truth behind the last scan `next_scan` returned.
    pub fn last_truth(&self) -> &ScanTruth {
        &self.truth
    }

    /// Advances the physics by one step with the current command: the wheel speeds ramp toward
    /// the command, the body velocity is set from them (skid-steer model), and rapier's solver
    /// resolves contacts, so the robot stops at obstacles instead of passing through them.
    pub fn step_physics(&mut self) {
        self.wheels.advance(self.cmd, self.dt_s);
        let (v, omega) = self.wheels.body_velocity();
        let body = &mut self.physics.bodies[self.robot_body];
        let heading = body.rotation().angle();
        let (s, c) = heading.sin_cos();
        body.set_linvel(Vector::new(c, s) * v as f32, true);
        body.set_angvel(omega as f32, true);
        let t_next = self.time_s + self.dt_s;
        for (i, (m, h)) in self.cfg.world.movers.iter().zip(&self.movers).enumerate() {
            let p = Pose::from_translation(vec2(m.place_at(i, t_next)));
            let body = &mut self.physics.bodies[*h];
            if m.present_at(self.time_s) == m.present_at(t_next) {
                body.set_next_kinematic_position(p);
            } else {
                // Coming into the world or leaving it: a jump, not a motion through it.
                body.set_position(p, true);
                body.set_next_kinematic_position(p);
            }
        }
        self.physics.step();
        self.time_s += self.dt_s;
        self.update_contacts();
    }

    /// Advances the physics by `seconds` (rounded to whole steps) without scanning.
    pub fn advance(&mut self, seconds: f64) {
        let steps = (seconds / self.dt_s).round().max(0.0) as u64;
        for _ in 0..steps {
            self.step_physics();
        }
    }

    /// Counts the colliders the robot touches after a step. Rapier's narrow phase also holds
    /// speculative contacts ahead of a possible impact, with solver contacts, at a distance that
    /// grows with the bodies' speeds (a robot turning in place at full rate has one 1.4 cm from
    /// a post it never reaches): a pair counts only when the shapes are within [`TOUCH_M`].
    fn update_contacts(&mut self) {
        let me = self.robot_collider;
        let colliders = &self.physics.colliders;
        let mine = &colliders[me];
        let now: BTreeSet<(u32, u32)> = self
            .physics
            .narrow_phase
            .contact_pairs_with(me)
            .filter(|p| p.has_any_active_contact())
            .map(|p| {
                if p.collider1 == me {
                    p.collider2
                } else {
                    p.collider1
                }
            })
            .filter(|&other| {
                let o = &colliders[other];
                parry2d::query::distance(mine.position(), mine.shape(), o.position(), o.shape())
                    .is_ok_and(|d| d.distance <= TOUCH_M)
            })
            .map(|other| other.into_raw_parts())
            .collect();
        let began = now.difference(&self.touching).count() as u64;
        self.contacts.events += began;
        let w = &self.wheels;
        if w.left_mps.abs().max(w.right_mps.abs()) < STILL_MPS {
            self.contacts.events_while_still += began;
        }
        self.contacts.touching = !now.is_empty();
        if self.contacts.touching {
            self.contacts.steps_in_contact += 1;
        }
        self.touching = now;
    }

    /// One sweep: steps the physics through one scan period and casts each beam from the pose
    /// the robot has at that beam's time (17.4 µs per step), so motion skews the scan.
    fn sweep(&mut self) -> Scan {
        let spec = self.cfg.laser.spec.clone();
        let stamp = self.time_s;
        let n = spec.step_count();
        let step_time = spec.step_time_s();
        self.laser.begin_sweep();
        let mut keyframes = Vec::with_capacity(self.steps_per_scan + 1);
        keyframes.push((self.time_s, self.true_pose()));
        for _ in 0..self.steps_per_scan {
            let (ta, pa) = *keyframes.last().expect("keyframes start non-empty");
            self.step_physics();
            let (tb, pb) = (self.time_s, self.true_pose());
            keyframes.push((tb, pb));
            // Interpolate the pose linearly over the step (exact for constant velocities).
            let (xa, ya, tha) = (pa.x(), pa.y(), pa.theta());
            let (dx, dy, dth) = (pb.x() - xa, pb.y() - ya, pa.between(&pb).theta());
            let scene = SweepScene::new(&self.physics.colliders, self.robot_collider);
            // The beams whose time falls in [ta, tb).
            let first = self.laser.beams_cast();
            let mut end = first;
            while end < n && stamp + end as f64 * step_time < tb {
                end += 1;
            }
            if end > first {
                let u = (stamp + first as f64 * step_time - ta) / (tb - ta);
                let du = step_time / (tb - ta);
                self.laser.cast_run(
                    &scene,
                    end - first,
                    [xa + dx * u, ya + dy * u, tha + dth * u],
                    [dx * du, dy * du, dth * du],
                );
            }
        }
        // A sweep longer than the period (not the UTM-30LX) finishes at the last pose.
        let scene = SweepScene::new(&self.physics.colliders, self.robot_collider);
        let last = keyframes.last().expect("keyframes start non-empty").1;
        while self.laser.beams_cast() < n {
            self.laser
                .cast_next(&scene, last.x(), last.y(), last.theta());
        }
        let (scan, labels, true_ranges_mm) = self.laser.finish_sweep(&scene, stamp);
        self.truth = ScanTruth {
            stamp_s: stamp,
            keyframes,
            labels,
            true_ranges_mm,
        };
        scan
    }
}

impl Laser for Sim {
    fn spec(&self) -> &LaserSpec {
        &self.cfg.laser.spec
    }

    fn next_scan(&mut self) -> Result<Scan, DeviceError> {
        Ok(self.sweep())
    }
}

impl Drive for Sim {
    fn command(&mut self, cmd: WheelCmd) -> Result<(), DeviceError> {
        self.cmd = cmd;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.cmd = WheelCmd::STOP;
        Ok(())
    }
}

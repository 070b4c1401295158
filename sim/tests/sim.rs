//! The simulator's contract: laser geometry, noise labels, determinism, and the robot's motion.

use odoless_robot::{Drive, Laser, Pose2, WheelCmd};
use odoless_sim::{
    ArenaConfig, BeamLabel, LaserConfig, ObjectConfig, RobotConfig, Sim, SimConfig, WorldConfig,
};

fn world(objects: Vec<ObjectConfig>) -> WorldConfig {
    WorldConfig {
        arena: ArenaConfig::default(),
        objects,
        movers: vec![],
    }
}

fn config(objects: Vec<ObjectConfig>, start: [f64; 3], noise_free: bool) -> SimConfig {
    SimConfig {
        world: world(objects),
        robot: RobotConfig {
            start,
            ..RobotConfig::default()
        },
        laser: LaserConfig {
            noise_free,
            ..LaserConfig::default()
        },
        ..SimConfig::default()
    }
}

/// Distance from `(x, y)` along `angle` to the first of the axis-aligned boxes (min, max),
/// seen from outside them (slab method), or `None`.
fn ray_box(x: f64, y: f64, angle: f64, min: [f64; 2], max: [f64; 2]) -> Option<f64> {
    let (dy, dx) = angle.sin_cos();
    let (tx1, tx2) = ((min[0] - x) / dx, (max[0] - x) / dx);
    let (ty1, ty2) = ((min[1] - y) / dy, (max[1] - y) / dy);
    let enter = tx1.min(tx2).max(ty1.min(ty2));
    let leave = tx1.max(tx2).min(ty1.max(ty2));
    (enter <= leave && enter > 0.0).then_some(enter)
}

/// Distance to the inside of the arena's walls from a point inside.
fn ray_walls(x: f64, y: f64, angle: f64, w: f64, h: f64) -> f64 {
    let (dy, dx) = angle.sin_cos();
    let along = |d: f64, p: f64, size: f64| match d {
        d if d > 1e-12 => (size - p) / d,
        d if d < -1e-12 => -p / d,
        _ => f64::INFINITY,
    };
    let (tx, ty) = (along(dx, x, w), along(dy, y, h));
    tx.min(ty)
}

#[test]
fn noise_free_ranges_equal_the_analytic_distance() {
    let boxes = [([0.3, 1.3], [0.6, 1.5]), ([1.4, 0.2], [1.7, 0.5])];
    let objects: Vec<ObjectConfig> = boxes
        .iter()
        .map(|(a, b)| ObjectConfig::Box {
            center_m: [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])],
            size_m: [b[0] - a[0], b[1] - a[1]],
            angle_deg: 0.0,
            reflectivity: 1.0,
        })
        .collect();
    for start in [[1.0, 1.0, 0.0], [0.8, 0.6, 37.0], [1.2, 1.4, -120.0]] {
        let mut sim = Sim::new(&config(objects_clone(&objects), start, true), 7).unwrap();
        let scan = sim.next_scan().unwrap();
        let spec = sim.spec().clone();
        let pose = sim.true_pose();
        let mut checked = 0;
        for (i, r) in scan.ranges_mm.iter().enumerate() {
            let a = pose.theta() + spec.angle_rad(scan.step(i));
            let mut d = ray_walls(pose.x(), pose.y(), a, 2.0, 2.0);
            for (lo, hi) in &boxes {
                if let Some(t) = ray_box(pose.x(), pose.y(), a, *lo, *hi) {
                    d = d.min(t);
                }
            }
            let err_mm = (f64::from(*r) - d * 1000.0).abs();
            assert!(
                err_mm <= 1.0,
                "start {start:?} step {}: range {r} mm, analytic {:.2} mm",
                scan.step(i),
                d * 1000.0
            );
            assert_eq!(sim.last_truth().labels[i], BeamLabel::Clean);
            checked += 1;
        }
        assert_eq!(checked, 1081);
    }
}

fn objects_clone(o: &[ObjectConfig]) -> Vec<ObjectConfig> {
    o.to_vec()
}

#[test]
fn step_angles_follow_the_documented_convention() {
    // Heading 0 at the centre of the empty arena: step 540 looks along +x at the right wall,
    // step 900 (+90°, counter-clockwise) at the top wall, step 180 (−90°) at the bottom wall.
    let mut sim = Sim::new(&config(vec![], [1.0, 0.7, 0.0], true), 1).unwrap();
    let scan = sim.next_scan().unwrap();
    assert_eq!(scan.ranges_mm.len(), 1081);
    assert_eq!(scan.ranges_mm[540], 1000);
    assert_eq!(scan.ranges_mm[900], 1300);
    assert_eq!(scan.ranges_mm[180], 700);
    // Step 0 at −135° meets the bottom wall (0.7 m below), step 1080 at +135° the left wall
    // (1.0 m to the left), both along the diagonals.
    let s2 = std::f64::consts::SQRT_2;
    assert!((f64::from(scan.ranges_mm[0]) - 700.0 * s2).abs() <= 1.0);
    assert!((f64::from(scan.ranges_mm[1080]) - 1000.0 * s2).abs() <= 1.0);
}

#[test]
fn turning_robot_skews_the_scan() {
    // A robot turning at full speed moves ≈ 1 mrad per 0.25° step group: the first and last
    // beams of a sweep were cast from different headings, as the truth keyframes show.
    let mut sim = Sim::new(&config(vec![], [1.0, 1.0, 0.0], true), 1).unwrap();
    sim.command(WheelCmd::new(-0.5, 0.5)).unwrap();
    for _ in 0..20 {
        sim.next_scan().unwrap();
    }
    let truth = sim.last_truth();
    let spec = sim.spec().clone();
    let start = truth.pose_at(truth.stamp_s);
    let end = truth.pose_at(truth.stamp_s + spec.sweep_s());
    let turned = start.between(&end).theta();
    let omega = 1.0 / (1.5 * 0.14);
    assert!((turned - omega * spec.sweep_s()).abs() < 0.01 * omega * spec.sweep_s() + 1e-4);
}

#[test]
fn mixed_pixels_only_at_depth_jumps_and_labels_agree_with_ranges() {
    let objects = vec![
        ObjectConfig::Cylinder {
            center_m: [0.7, 1.2],
            radius_m: 0.08,
            reflectivity: 1.0,
        },
        ObjectConfig::Box {
            center_m: [1.4, 1.1],
            size_m: [0.2, 0.3],
            angle_deg: 20.0,
            reflectivity: 1.0,
        },
    ];
    let mut cfg = config(objects, [1.0, 0.4, 90.0], false);
    cfg.laser.mixed_pixel_rate = 1.0;
    let jump_mm = cfg.laser.mixed_pixel_min_jump_m * 1000.0;
    let mut sim = Sim::new(&cfg, 3).unwrap();
    sim.command(WheelCmd::new(-0.15, 0.15)).unwrap();
    let mut mixed = 0;
    for _ in 0..200 {
        let scan = sim.next_scan().unwrap();
        let truth = sim.last_truth();
        let n = scan.ranges_mm.len();
        for i in 0..n {
            let r = f64::from(scan.ranges_mm[i]);
            let t = f64::from(truth.true_ranges_mm[i]);
            match truth.labels[i] {
                BeamLabel::NoReturn | BeamLabel::Dropout => assert!(r < 23.0),
                BeamLabel::Clean => assert!((r - t).abs() <= 60.0, "clean {r} vs {t}"),
                BeamLabel::Noisy => assert!((r - t).abs() <= 200.0, "noisy {r} vs {t}"),
                BeamLabel::MixedPixel => {
                    mixed += 1;
                    let far = |j: usize| match truth.true_ranges_mm[j] {
                        0 => f64::INFINITY,
                        v => f64::from(v),
                    };
                    let nb: Vec<f64> = [i.wrapping_sub(1), i + 1]
                        .into_iter()
                        .filter(|j| *j < n)
                        .map(far)
                        .collect();
                    assert!(
                        nb.iter().any(|v| (v - t).abs() > jump_mm),
                        "mixed pixel at step {i} without a depth jump: {t} vs {nb:?}"
                    );
                    // The mixed range lies between the near and the far surface.
                    let lo = nb.iter().copied().fold(t, f64::min);
                    let hi = nb
                        .iter()
                        .copied()
                        .filter(|v| v.is_finite())
                        .fold(t, f64::max);
                    assert!(
                        r >= lo - 5.0 && r <= hi + 5.0,
                        "mixed {r} outside [{lo}, {hi}]"
                    );
                }
            }
        }
    }
    assert!(mixed > 20, "only {mixed} mixed pixels in 200 scans");
}

fn scans(seed: u64, n: usize) -> Vec<Vec<u32>> {
    let cfg = config(
        vec![ObjectConfig::Cylinder {
            center_m: [0.6, 1.2],
            radius_m: 0.1,
            reflectivity: 1.0,
        }],
        [1.0, 0.5, 90.0],
        false,
    );
    let mut sim = Sim::new(&cfg, seed).unwrap();
    sim.command(WheelCmd::new(0.2, 0.3)).unwrap();
    (0..n).map(|_| sim.next_scan().unwrap().ranges_mm).collect()
}

#[test]
fn same_seed_same_scans_other_seed_other_noise() {
    let a = scans(11, 40);
    assert_eq!(a, scans(11, 40));
    let b = scans(12, 40);
    assert_ne!(a, b);
    // Only the noise differs: the scans agree to within a few centimetres on most beams.
    let close = a[0]
        .iter()
        .zip(&b[0])
        .filter(|(x, y)| x.abs_diff(**y) < 60)
        .count();
    assert!(close > 1000, "{close} of 1081 beams agree");
}

#[test]
fn robot_driven_at_a_wall_stops_at_it_and_reports_the_contact() {
    // Start 0.5 m below the top wall, facing it; drive for 3 s at full speed.
    let mut sim = Sim::new(&config(vec![], [1.0, 1.5, 90.0], true), 1).unwrap();
    sim.command(WheelCmd::new(0.5, 0.5)).unwrap();
    sim.advance(3.0);
    let p = sim.true_pose();
    let half_length = 0.10;
    assert!(
        p.y() + half_length <= 2.0 + 0.003,
        "robot front at y = {:.4} m, inside the wall at 2.0 m",
        p.y() + half_length
    );
    assert!(
        p.y() + half_length > 2.0 - 0.01,
        "robot stopped short at {p}"
    );
    let c = sim.contacts();
    assert!(c.events >= 1 && c.touching, "contact not reported: {c:?}");
    sim.stop().unwrap();
}

#[test]
fn equal_wheel_speeds_drive_straight() {
    let mut sim = Sim::new(&config(vec![], [0.3, 0.3, 45.0], true), 1).unwrap();
    sim.command(WheelCmd::new(0.3, 0.3)).unwrap();
    sim.advance(2.0);
    let p = sim.true_pose();
    let start = Pose2::new(0.3, 0.3, 45f64.to_radians());
    let local = start.between(&p);
    assert!(local.y().abs() < 1e-4, "lateral drift {}", local.y());
    assert!(
        local.theta().abs() < 1e-4,
        "heading drift {}",
        local.theta()
    );
    // 2 s at 0.3 m/s minus the acceleration ramp (0.3 / 2.0 m/s² = 0.15 s → 2.25 cm short).
    assert!(
        (local.x() - (0.6 - 0.0225)).abs() < 0.003,
        "travelled {}",
        local.x()
    );
    assert_eq!(sim.contacts().events, 0);
}

#[test]
fn opposite_wheel_speeds_turn_in_place_at_the_icr_rate() {
    let mut sim = Sim::new(&config(vec![], [1.0, 1.0, 0.0], true), 1).unwrap();
    sim.command(WheelCmd::new(-0.21, 0.21)).unwrap();
    sim.advance(0.5); // past the acceleration ramp
    let a = sim.true_pose();
    let t0 = sim.time_s();
    sim.advance(1.0);
    let b = sim.true_pose();
    let omega = a.between(&b).theta() / (sim.time_s() - t0);
    let expected = (0.21 - -0.21) / (1.5 * 0.14);
    assert!(
        (omega - expected).abs() < 1e-3 * expected,
        "ω = {omega}, expected {expected}"
    );
    assert!(
        a.distance_m(&b) < 1e-4,
        "the centre moved {} m",
        a.distance_m(&b)
    );
}

/// The robot turns in place at full rate for `seconds` next to a post of radius 0.08 m whose
/// surface is `gap_m` beyond the footprint's corners (circumscribed radius 0.128 m); returns the
/// contact events and the smallest clearance seen after each physics step.
fn turn_beside_a_post(gap_m: f64, seconds: f64) -> (u64, f64) {
    let reach = 0.5 * 0.20f64.hypot(0.16);
    let cfg = config(
        vec![ObjectConfig::Cylinder {
            center_m: [1.0 + reach + gap_m + 0.08, 1.0],
            radius_m: 0.08,
            reflectivity: 1.0,
        }],
        [1.0, 1.0, 0.0],
        true,
    );
    let mut sim = Sim::new(&cfg, 1).unwrap();
    sim.command(WheelCmd::new(1.0, -1.0)).unwrap();
    let mut closest = f64::INFINITY;
    while sim.time_s() < seconds {
        sim.step_physics();
        closest = closest.min(sim.clearance_m());
    }
    (sim.contacts().events, closest)
}

#[test]
fn a_turn_that_clears_a_post_is_not_a_collision_and_one_that_does_not_is() {
    // 1.4 cm clear (paper-arena seed 7): rapier keeps a speculative contact with the post at
    // that distance while the corners sweep past it at full rate, which once counted as a
    // collision.
    let (events, closest) = turn_beside_a_post(0.014, 3.0);
    assert!(closest > 0.012, "closest approach {closest} m");
    assert_eq!(
        events, 0,
        "a turn {closest} m clear of the post counted as a contact"
    );
    // 1 cm inside the corners' circle: the turn hits the post.
    let (events, closest) = turn_beside_a_post(-0.01, 3.0);
    assert!(
        events >= 1,
        "no contact reported; closest approach {closest} m"
    );
    assert!(closest < 1e-3, "closest approach {closest} m");
}

#[test]
fn start_inside_an_obstacle_is_an_error() {
    let cfg = config(
        vec![ObjectConfig::Cylinder {
            center_m: [1.0, 1.0],
            radius_m: 0.2,
            reflectivity: 1.0,
        }],
        [1.0, 1.0, 0.0],
        true,
    );
    let err = Sim::new(&cfg, 1)
        .err()
        .expect("start inside a cylinder must fail");
    assert!(err.to_string().contains("overlaps"), "{err}");
}

#[test]
fn the_sweep_scene_finds_the_same_first_hit_as_every_collider() {
    // The laser's flat box pre-test must never miss a hit that an exhaustive cast finds.
    let objects = vec![
        ObjectConfig::Polygon {
            points_m: vec![[1.45, 0.45], [1.75, 0.45], [1.6, 0.75]],
            reflectivity: 1.0,
        },
        ObjectConfig::Box {
            center_m: [0.4, 1.45],
            size_m: [0.3, 0.12],
            angle_deg: 30.0,
            reflectivity: 1.0,
        },
        ObjectConfig::Cylinder {
            center_m: [1.0, 1.3],
            radius_m: 0.06,
            reflectivity: 1.0,
        },
    ];
    let sim = Sim::new(&config(objects, [1.0, 0.3, 90.0], true), 1).unwrap();
    let scene = odoless_sim::SweepScene::new(&sim.physics.colliders, sim.robot_collider);
    for k in 0..20_000 {
        let a = k as f32 * 0.000_314_159_27 * 1.000_37;
        let (s, c) = a.sin_cos();
        let dir = rapier2d::prelude::Vector::new(c, s);
        let o = rapier2d::prelude::Vector::new(
            0.2 + (k % 97) as f32 * 0.017,
            0.1 + (k % 89) as f32 * 0.02,
        );
        let fast = scene.cast(o, dir, 30.0);
        let all = scene.cast_exhaustive(o, dir, 30.0);
        match (fast, all) {
            (Some(f), Some(e)) => {
                // The slab test of an axis-aligned box and parry's cast agree to float rounding.
                assert!(
                    (f.range_m - e.range_m).abs() < 1e-5,
                    "ray {k} from {o:?} at {a}: {f:?} vs {e:?}"
                );
                assert!(
                    (f.cos_incidence - e.cos_incidence).abs() < 1e-4,
                    "ray {k}: {f:?} vs {e:?}"
                );
            }
            (None, None) => {}
            other => panic!("ray {k} from {o:?} at {a}: {other:?}"),
        }
    }
}

#[test]
fn a_moving_obstacle_follows_its_path_and_the_laser_sees_it() {
    let mut cfg = config(vec![], [1.0, 0.3, 90.0], true);
    cfg.world.movers.push(odoless_sim::MoverConfig {
        radius_m: 0.1,
        waypoints_m: vec![[0.3, 1.2], [1.7, 1.2]],
        speed_mps: 0.5,
        start_delay_s: 0.0,
        back_and_forth: true,
        waits_s: vec![],
        appear_s: 0.0,
        disappear_s: None,
        reflectivity: 1.0,
    });
    let mut sim = Sim::new(&cfg, 1).unwrap();
    let mut ahead = Vec::new();
    for _ in 0..240 {
        let scan = sim.next_scan().unwrap();
        ahead.push(scan.ranges_mm[540]);
    }
    // 6 s at 0.5 m/s on a 1.4 m path walked back and forth: 3 m → back at x = 0.3 + 0.2.
    let p = sim.mover_positions()[0].unwrap();
    assert!(
        (p[0] - 0.5).abs() < 0.01 && (p[1] - 1.2).abs() < 1e-6,
        "mover at {p:?}"
    );
    // Straight ahead the laser sees the top wall (1.7 m) or, while the mover crosses, its
    // near side (0.8 m).
    assert!(ahead.contains(&1700));
    assert!(ahead.iter().any(|r| (795..=805).contains(r)), "{ahead:?}");
}

/// A mover that comes in at 1 s, stands 2 s at its middle waypoint (a doorway) and leaves at
/// 5 s: the laser sees it only while it is in the world, standing still while it waits.
#[test]
fn a_mover_appears_waits_at_a_waypoint_and_disappears() {
    let mut cfg = config(vec![], [1.0, 0.3, 90.0], true);
    cfg.world.movers.push(odoless_sim::MoverConfig {
        radius_m: 0.1,
        waypoints_m: vec![[0.4, 1.2], [1.0, 1.2], [1.6, 1.2]],
        speed_mps: 0.5,
        start_delay_s: 0.0,
        back_and_forth: false,
        waits_s: vec![0.0, 2.0, 0.0],
        appear_s: 1.0,
        disappear_s: Some(5.0),
        reflectivity: 1.0,
    });
    let m = cfg.world.movers[0].clone();
    // 0.6 m at 0.5 m/s: at the doorway at 1.2 s, there until 3.2 s, at the end at 4.4 s.
    for (t, x) in [
        (0.6, 0.7),
        (1.2, 1.0),
        (2.0, 1.0),
        (3.2, 1.0),
        (3.8, 1.3),
        (4.6, 1.6),
    ] {
        let p = m.position_at(t);
        assert!(
            (p[0] - x).abs() < 1e-9 && (p[1] - 1.2).abs() < 1e-9,
            "at {t} s: {p:?}"
        );
    }
    let mut sim = Sim::new(&cfg, 1).unwrap();
    let mut ahead = Vec::new();
    for _ in 0..240 {
        let scan = sim.next_scan().unwrap();
        let present = sim.mover_positions()[0];
        ahead.push((scan.stamp_s, scan.ranges_mm[540], present));
    }
    for (t, range_mm, present) in ahead {
        // Straight ahead from (1.0, 0.3): the mover's near side at 0.8 m while it stands in
        // the doorway, else the top wall at 1.7 m.
        if (1.3..3.1).contains(&t) {
            assert!((795..=805).contains(&range_mm), "at {t} s: {range_mm} mm");
            assert!(present.is_some());
        }
        if !(0.95..=5.05).contains(&t) {
            assert_eq!(range_mm, 1700, "at {t} s");
            assert_eq!(present, None, "at {t} s");
        }
    }
}

/// A concave polygon is its outline, not its hull: looking into the notch of an L, the laser
/// sees the notch's inner wall (1.1 m) where the hull would put a face at 0.7 m; an outline
/// that crosses itself is an error that names the key.
#[test]
fn a_concave_polygon_keeps_its_notch_and_a_crossed_one_is_an_error() {
    let l = vec![
        [0.5, 1.0],
        [1.5, 1.0],
        [1.5, 1.2],
        [0.7, 1.2],
        [0.7, 1.6],
        [0.5, 1.6],
    ];
    let cfg = config(
        vec![ObjectConfig::Polygon {
            points_m: l,
            reflectivity: 1.0,
        }],
        [1.8, 1.4, 180.0],
        true,
    );
    let mut sim = Sim::new(&cfg, 1).unwrap();
    let scan = sim.next_scan().unwrap();
    let ahead = scan.ranges_mm[540];
    assert!((1095..=1105).contains(&ahead), "{ahead} mm");
    assert!(sim.obstacle_at([0.6, 1.5]) && !sim.obstacle_at([1.0, 1.4]));
    let crossed = config(
        vec![ObjectConfig::Polygon {
            points_m: vec![[0.2, 0.2], [0.8, 0.4], [0.8, 0.2], [0.2, 0.6]],
            reflectivity: 1.0,
        }],
        [1.5, 1.5, 0.0],
        true,
    );
    let err = Sim::new(&crossed, 1)
        .err()
        .expect("a crossed outline must fail");
    assert!(
        err.to_string().contains("world.objects[0].points_m") && err.to_string().contains("cross"),
        "{err}"
    );
}

/// Issue 16 item 6: twenty scans standing before a dark box, a bright cylinder and the walls.
fn intensity_scans(cfg: &SimConfig, seed: u64) -> Vec<odoless_robot::Scan> {
    let mut sim = Sim::new(cfg, seed).unwrap();
    (0..20).map(|_| sim.next_scan().unwrap()).collect()
}

fn intensity_room(intensity_noise: f64) -> SimConfig {
    let mut cfg = config(
        vec![
            // Straight ahead (step 540), 0.5 m away, reflecting half as much as a wall.
            ObjectConfig::Box {
                center_m: [1.0, 0.9],
                size_m: [0.3, 0.2],
                angle_deg: 0.0,
                reflectivity: 0.5,
            },
            // To the right, twice as bright.
            ObjectConfig::Cylinder {
                center_m: [1.6, 0.3],
                radius_m: 0.1,
                reflectivity: 2.0,
            },
        ],
        [1.0, 0.3, 90.0],
        false,
    );
    cfg.laser.intensity_noise = intensity_noise;
    cfg
}

#[test]
fn intensities_fall_with_range_and_incidence_differ_by_surface_and_are_noisy() {
    let cfg = intensity_room(LaserConfig::default().intensity_noise);
    let scans = intensity_scans(&cfg, 3);
    let mean = |i: usize| {
        let v: Vec<f64> = scans
            .iter()
            .map(|s| f64::from(s.intensities.as_ref().unwrap()[i]))
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
        (m, sd)
    };
    // Noisy: σ > 0 over 20 scans on every beam that returned, about the model's 0.73 %.
    let valid: Vec<usize> = (0..1081)
        .filter(|i| scans.iter().all(|s| s.ranges_mm[*i] >= 23))
        .collect();
    assert!(
        valid.len() > 900,
        "{} beams returned in every scan",
        valid.len()
    );
    let rel: Vec<f64> = valid
        .iter()
        .map(|i| {
            let (m, sd) = mean(*i);
            sd / m
        })
        .collect();
    assert!(
        rel.iter().all(|r| *r > 0.0),
        "a beam's intensity never changed"
    );
    let mean_rel = rel.iter().sum::<f64>() / rel.len() as f64;
    assert!((0.004..0.012).contains(&mean_rel), "relative σ {mean_rel}");
    // The back wall behind the sides of the box (1.7 m, normal incidence) against the bottom
    // wall far to the right (grazing): falls with range and incidence as the model says.
    let model = |r_m: f64, cos: f64, refl: f64| {
        let l = LaserConfig::default();
        l.intensity_at_1m
            * refl
            * r_m.powf(-l.intensity_range_exponent)
            * cos.powf(l.intensity_incidence_exponent)
    };
    let range = |i: usize| f64::from(scans[0].ranges_mm[i]) / 1000.0;
    let (box_i, _) = mean(540);
    assert!((range(540) - 0.5).abs() < 0.05, "{}", range(540));
    let want = model(0.5, 1.0, 0.5);
    assert!(
        (box_i / want - 1.0).abs() < 0.02,
        "box {box_i} vs model {want}"
    );
    // The back wall at 1.7 m, seen past the box's left side 25° off the normal (step 640).
    let angle = (640f64 - 540.0) * 0.25f64.to_radians();
    assert!(
        (range(640) - 1.7 / angle.cos()).abs() < 0.05,
        "{}",
        range(640)
    );
    let (wall_i, _) = mean(640);
    let want = model(range(640), angle.cos(), 1.0);
    assert!(
        (wall_i / want - 1.0).abs() < 0.02,
        "wall {wall_i} vs model {want}"
    );
    assert!(
        wall_i > box_i,
        "a wall three times as far, twice as bright, reads brighter"
    );
    // Along the left wall (x = 0, 1 m away at step 900), farther and more oblique: dimmer.
    let along: Vec<f64> = [900, 840, 800, 770].iter().map(|i| mean(*i).0).collect();
    assert!(along.windows(2).all(|w| w[1] < w[0]), "{along:?}");
    // The bright cylinder to the right (0.5 m at step 180): twice a wall's at that range.
    assert!((range(180) - 0.5).abs() < 0.02, "{}", range(180));
    let (cyl_i, _) = mean(180);
    let want = model(0.5, 1.0, 2.0);
    assert!(
        (cyl_i / want - 1.0).abs() < 0.02,
        "cylinder {cyl_i} vs model {want}"
    );
}

#[test]
fn intensity_noise_has_its_own_stream_and_replays() {
    let cfg = intensity_room(0.0073);
    let a = intensity_scans(&cfg, 5);
    assert_eq!(
        a,
        intensity_scans(&cfg, 5),
        "same scenario and seed, other scans"
    );
    // The ranges never depend on the intensity model.
    let quiet = intensity_scans(&intensity_room(0.0), 5);
    for (x, y) in a.iter().zip(&quiet) {
        assert_eq!(x.ranges_mm, y.ranges_mm);
        assert_ne!(x.intensities, y.intensities);
    }
}

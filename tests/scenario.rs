//! Scenario files: malformed files give clear errors; the paper arena is what it claims to be.

use odoless::scenario::{Scenario, ScenarioError};
use odoless_robot::Laser;
use odoless_robot::nalgebra::Point2;
use odoless_sim::Sim;
use std::path::Path;

const PAPER_ARENA: &str = "scenarios/paper-arena.toml";

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml(text, Path::new("bad.toml"))
}

#[test]
fn unknown_key_names_file_line_column_and_key() {
    let text = "name = \"x\"\n[world.arena]\nwidth_m = 2.0\nwidht_m = 3.0\n";
    let err = parse(text).unwrap_err().to_string();
    assert!(err.starts_with("bad.toml:4:1:"), "{err}");
    assert!(err.contains("widht_m"), "{err}");
}

#[test]
fn wrong_type_names_the_position() {
    let text = "name = \"x\"\n[world.arena]\nwidth_m = \"two\"\n";
    let err = parse(text).unwrap_err();
    match &err {
        ScenarioError::Parse { line, column, .. } => assert_eq!((*line, *column), (3, 11)),
        other => panic!("expected a parse error, got {other}"),
    }
    assert!(err.to_string().contains("bad.toml:3:11"), "{err}");
}

#[test]
fn missing_arena_is_an_error() {
    let err = parse("name = \"x\"\n[world]\n").unwrap_err().to_string();
    assert!(err.contains("arena"), "{err}");
    assert!(err.starts_with("bad.toml:"), "{err}");
    let err = parse("name = \"x\"\n").unwrap_err().to_string();
    assert!(err.contains("world"), "{err}");
}

#[test]
fn a_malformed_reflectivity_names_file_line_and_key() {
    // Issue 16 item 6: out of range or of the wrong type, on an object, the walls or a mover.
    let object = |v: &str| {
        format!(
            "name = \"x\"\n[world.arena]\n[[world.objects]]\nshape = \"cylinder\"\n\
             center_m = [1.0, 1.0]\nradius_m = 0.1\nreflectivity = {v}\n"
        )
    };
    for v in ["-1.0", "0.0", "1e9", "nan", "\"shiny\""] {
        let err = parse(&object(v)).unwrap_err().to_string();
        assert!(err.starts_with("bad.toml:"), "{v}: {err}");
        assert!(err.contains("reflectivity"), "{v}: {err}");
    }
    let err = parse(&object("-1.0")).unwrap_err().to_string();
    assert!(err.contains("got -1"), "{err}");
    let walls = "name = \"x\"\n[world.arena]\nwidth_m = 2.0\nreflectivity = -2\n";
    let err = parse(walls).unwrap_err().to_string();
    assert!(err.starts_with("bad.toml:4:"), "{err}");
    assert!(err.contains("reflectivity"), "{err}");
    // A good value is read and the default is 1.
    let s = parse(&object("0.4")).unwrap();
    assert_eq!(s.world.objects[0].reflectivity(), 0.4);
    assert_eq!(s.world.arena.reflectivity, 1.0);
}

#[test]
fn impossible_values_name_the_key() {
    let text = "name = \"x\"\n[world.arena]\n[robot]\nslip = 0.5\n";
    let err = parse(text).unwrap_err().to_string();
    assert!(err.contains("robot.slip"), "{err}");
    let text = "name = \"x\"\n[world.arena]\n[[goals]]\nposition_m = [5.0, 1.0]\n";
    let err = parse(text).unwrap_err().to_string();
    assert!(err.contains("goals[0]"), "{err}");
}

#[test]
fn garbage_is_an_error_not_a_panic() {
    for text in [
        "",
        "\u{0}\u{1}",
        "[[[",
        "name = 1",
        "name = \"x\"\nworld = 3",
    ] {
        assert!(parse(text).is_err(), "{text:?} parsed");
    }
    let err = Scenario::from_file(Path::new("no/such/file.toml")).unwrap_err();
    assert!(err.to_string().contains("no/such/file.toml"), "{err}");
}

#[test]
fn paper_arena_has_what_the_issue_asks_for() {
    let s = Scenario::from_file(Path::new(PAPER_ARENA)).unwrap();
    assert_eq!(s.world.arena.width_m, 2.0);
    assert_eq!(s.world.arena.height_m, 2.0);
    assert!(s.world.objects.len() >= 5);
    let shapes: std::collections::BTreeSet<String> = s
        .world
        .objects
        .iter()
        .map(|o| {
            format!("{o:?}")
                .split_whitespace()
                .next()
                .unwrap()
                .to_string()
        })
        .collect();
    assert!(shapes.len() >= 3, "{shapes:?}");
    assert_eq!(s.robot.start, [1.0, 0.2, 90.0]);
    let goal = s.goals[0].position_m;
    assert!(goal[1] > 1.6, "goal not near the top: {goal:?}");

    // The straight line from start to goal is blocked.
    let sim = Sim::new(&s.sim_config(), s.seed).unwrap();
    let blocked = (0..=1000).any(|i| {
        let t = f64::from(i) / 1000.0;
        let p = [
            s.robot.start[0] + t * (goal[0] - s.robot.start[0]),
            s.robot.start[1] + t * (goal[1] - s.robot.start[1]),
        ];
        sim.obstacle_at(p)
    });
    assert!(blocked, "the straight line from start to goal is free");
}

#[test]
fn paper_arena_hides_one_object_from_the_start_pose() {
    let s = Scenario::from_file(Path::new(PAPER_ARENA)).unwrap();
    let mut sim = Sim::new(&s.sim_config(), s.seed).unwrap();
    let scan = sim.next_scan().unwrap();
    let spec = sim.spec().clone();
    let truth = sim.last_truth().clone();
    let pose = truth.pose_at_start();
    let hits: Vec<Point2<f64>> = truth
        .true_ranges_mm
        .iter()
        .enumerate()
        .filter(|(_, r)| **r > 0)
        .map(|(i, r)| {
            let a = spec.angle_rad(scan.step(i));
            let r = f64::from(*r) / 1000.0;
            pose.transform_point(&Point2::new(r * a.cos(), r * a.sin()))
        })
        .collect();
    // Every object but the hidden one is seen by at least one beam; the hidden one by none.
    let mut hidden = 0;
    for o in &s.world.objects {
        let near = |p: &Point2<f64>| match o {
            odoless_sim::ObjectConfig::Cylinder {
                center_m, radius_m, ..
            } => ((p.x - center_m[0]).hypot(p.y - center_m[1]) - radius_m).abs() < 0.01,
            odoless_sim::ObjectConfig::Box {
                center_m, size_m, ..
            } => {
                (p.x - center_m[0]).hypot(p.y - center_m[1])
                    < 0.5 * size_m[0].hypot(size_m[1]) + 0.01
            }
            odoless_sim::ObjectConfig::Polygon { points_m, .. } => points_m
                .iter()
                .any(|v| (p.x - v[0]).hypot(p.y - v[1]) < 0.35),
        };
        if !hits.iter().any(near) {
            hidden += 1;
            assert!(
                matches!(o, odoless_sim::ObjectConfig::Cylinder { center_m, .. } if *center_m == [1.0, 1.3]),
                "an unexpected object is unseen: {o:?}"
            );
        }
    }
    assert_eq!(hidden, 1, "exactly one object must be hidden at the start");
}

//! Issue 18: outputs a CI job can trust. Each test names the defect of the issue it guards:
//! one bad scenario ended the suite with no table and no JUnit file (1), keys were accepted and
//! ignored (2), a replay did not start where the recording did (3), output problems showed
//! only after the work (4), and the exit codes mixed failed expectations with bad input (5).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn odoless() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odoless"))
}

/// A fresh scratch folder for one test.
fn scratch(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("issue18-{tag}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Defect 1: a suite with a malformed file (a type error) and an impossible one (a negative
/// arena) runs its good scenario, lists both bad files as errors in the table and the JUnit
/// report, and exits 2 (input error).
#[test]
fn defect_1_a_bad_scenario_is_an_errored_case_and_the_rest_runs() {
    let dir = scratch("suite");
    let suite = dir.join("suite");
    std::fs::create_dir_all(&suite).unwrap();
    std::fs::copy("scenarios/unreachable.toml", suite.join("a-good.toml")).unwrap();
    std::fs::write(
        suite.join("b-typo.toml"),
        "name = \"typo\"\nseed = \"one\"\n[world.arena]\n",
    )
    .unwrap();
    std::fs::write(
        suite.join("c-negative.toml"),
        "name = \"negative\"\n[world.arena]\nwidth_m = -2.0\n",
    )
    .unwrap();
    let junit = dir.join("junit.xml");
    let out = dir.join("out");
    let o = odoless()
        .arg("run")
        .arg(&suite)
        .arg("--junit")
        .arg(&junit)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let all = text(&o);
    assert_eq!(o.status.code(), Some(2), "{all}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let row = |name: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no row for {name}: {all}"))
            .to_string()
    };
    assert!(row("unreachable").contains("PASS"), "{all}");
    assert!(row("b-typo ").contains("ERROR"), "{all}");
    assert!(row("c-negative ").contains("ERROR"), "{all}");
    // The errors name the file, the line and the key.
    assert!(stdout.contains("b-typo.toml:2:"), "{all}");
    assert!(stdout.contains("seed"), "{all}");
    assert!(stdout.contains("width_m"), "{all}");
    // The good scenario's outputs are there.
    assert!(out.join("a-good/report.json").exists(), "{all}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains("tests=\"3\""), "{xml}");
    assert!(xml.contains("errors=\"2\""), "{xml}");
    assert!(xml.contains("name=\"unreachable\""), "{xml}");
    assert_eq!(xml.matches("<error message=").count(), 2, "{xml}");
    assert!(xml.contains("b-typo.toml:2:"), "{xml}");
}

//! Issue 17, item 4: `odoless run DIR --html report.html` writes one self-contained page that
//! a browser renders: the suite's table (a row per scenario, as in the JUnit report) and each
//! scenario's pictures, decoded. Checked in headless Chromium (Debian's `chromium`; installed
//! by the test with apt-get when it runs as root and the browser is missing).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Instant;

fn odoless() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_odoless"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn scratch(tag: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("html_report_{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const CHROMIUM: &str = "/usr/bin/chromium";

/// Headless Chromium, installed once per test binary if need be.
fn chromium() -> &'static Path {
    static READY: OnceLock<()> = OnceLock::new();
    READY.get_or_init(|| {
        if Path::new(CHROMIUM).exists() {
            return;
        }
        let uid = Command::new("id").arg("-u").output().map_or_else(
            |_| String::new(),
            |o| String::from_utf8_lossy(&o.stdout).trim().to_string(),
        );
        assert!(
            uid == "0",
            "this test needs headless Chromium at {CHROMIUM}; it is missing and the test is not \
             root, so it cannot install it: run `sudo apt-get install -y chromium` first"
        );
        let started = Instant::now();
        let install = || {
            Command::new("apt-get")
                .args(["install", "-y", "--no-install-recommends", "chromium"])
                .env("DEBIAN_FRONTEND", "noninteractive")
                .status()
                .is_ok_and(|s| s.success())
        };
        if !install() {
            // A fresh machine has no package lists yet.
            let updated = Command::new("apt-get")
                .arg("update")
                .status()
                .is_ok_and(|s| s.success());
            assert!(
                updated && install(),
                "apt-get could not install chromium (see its output above)"
            );
        }
        eprintln!(
            "installed chromium with apt-get in {:.0} s",
            started.elapsed().as_secs_f64()
        );
        assert!(
            Path::new(CHROMIUM).exists(),
            "apt-get installed chromium but {CHROMIUM} is missing"
        );
    });
    Path::new(CHROMIUM)
}

/// Chromium on `page` with `args`, headless; its stdout.
fn browse(page: &Path, args: &[&str]) -> String {
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    let o = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--virtual-time-budget=15000",
        ])
        .args(args)
        .arg(&url)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).to_string()
}

#[test]
fn the_suite_page_renders_its_table_and_pictures_in_chromium() {
    let dir = scratch("suite");
    let suite = dir.join("scenarios");
    std::fs::create_dir_all(&suite).unwrap();
    for s in ["close-start", "paper-arena"] {
        let from = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{s}.toml"));
        std::fs::copy(from, suite.join(format!("{s}.toml"))).unwrap();
    }
    let out = dir.join("out");
    let page = dir.join("report.html");
    let junit = dir.join("junit.xml");
    let o = odoless()
        .arg("run")
        .arg(&suite)
        .arg("--out")
        .arg(&out)
        .arg("--html")
        .arg(&page)
        .arg("--junit")
        .arg(&junit)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: the pictures are in the page, nothing is fetched.
    assert!(!html.contains("src=\"http") && !html.contains("src=\"file"));
    assert_eq!(html.matches("src=\"data:image/png;base64,").count(), 2);
    assert_eq!(html.matches("src=\"data:image/gif;base64,").count(), 2);

    let dom = browse(&page, &["--dump-dom"]);
    // Every picture decoded (the page's script counts them once all have).
    assert!(
        dom.contains("data-images-decoded=\"4\""),
        "not all four pictures decoded: {}",
        dom.lines()
            .find(|l| l.contains("<body"))
            .unwrap_or("no <body>")
    );
    // A row per scenario, with its verdict and ATE as its report has them, and as many rows
    // as the JUnit report has test cases.
    let xml = std::fs::read_to_string(&junit).unwrap();
    let rows = dom.matches("<tr class=\"case\"").count();
    assert_eq!(rows, xml.matches("<testcase ").count());
    assert_eq!(rows, 2);
    for s in ["close-start", "paper-arena"] {
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join(s).join("report.json")).unwrap())
                .unwrap();
        let verdict = if report["passed"] == true {
            "PASS"
        } else {
            "FAIL"
        };
        let row_start = dom
            .find(&format!("<tr class=\"case\" data-scenario=\"{s}\""))
            .unwrap_or_else(|| panic!("no row for {s}"));
        let row = &dom[row_start..row_start + dom[row_start..].find("</tr>").unwrap()];
        assert!(
            row.contains(&format!("data-verdict=\"{verdict}\"")),
            "{row}"
        );
        let ate_mm = report["ate_rmse_m"].as_f64().unwrap() * 1000.0;
        assert!(row.contains(&format!("<td>{ate_mm:.1}</td>")), "{row}");
        // Its section: the description, the expectations.
        assert!(dom.contains(&format!("<section class=\"scenario\" id=\"{s}\">")));
    }
    assert!(dom.contains("<h3>Expectations</h3>"));

    // And drawn: a screenshot shows the pictures' colours (the goal's magenta squares).
    let shot = dir.join("shot.png");
    browse(
        &page,
        &[
            &format!("--screenshot={}", shot.display()),
            "--window-size=1400,2600",
            "--hide-scrollbars",
        ],
    );
    let img = image::open(&shot).unwrap().to_rgb8();
    let goal = odoless::picture::colour::GOAL.0;
    let magenta = img
        .pixels()
        .filter(|p| (0..3).all(|i| (i32::from(p[i]) - i32::from(goal[i])).abs() <= 12))
        .count();
    assert!(
        magenta > 100,
        "{magenta} goal-coloured pixels in the screenshot"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

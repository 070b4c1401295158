//! Issue 17, item 5: the CI recipe `.github/workflows/odoless.yml` works. Its sweep job's
//! steps run here as its matrix of shards would (a cheap grid in place of the workflow's), the
//! artifacts are passed on as the workflow names them, its rank job merges them, and the merged
//! ranking is the unsharded sweep's. Every `odoless` command the workflow runs exists with the
//! options it gives.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod output_common;
use output_common::text;

const WORKFLOW: &str = ".github/workflows/odoless.yml";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// One step of a job: its `run:` script (inline or a `|` block) and its `with:` values.
#[derive(Debug, Default)]
struct Step {
    run: Option<String>,
    uses: Option<String>,
    with: Vec<(String, String)>,
}

impl Step {
    fn with(&self, key: &str) -> Option<&str> {
        self.with
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// The lines of the job `name` (two-space indented under `jobs:`), without the job's own line.
fn job<'a>(workflow: &'a str, name: &str) -> Vec<&'a str> {
    let head = format!("  {name}:");
    let mut lines = workflow.lines().skip_while(|l| *l != head);
    assert!(lines.next().is_some(), "{WORKFLOW} has no job `{name}`");
    lines
        .take_while(|l| l.is_empty() || l.starts_with("   "))
        .collect()
}

/// The steps of a job, in the subset of YAML the workflow is written in: each step a `- `
/// item at six spaces, `run: |` blocks indented below it, `with:` keys one level down.
fn steps(job: &[&str]) -> Vec<Step> {
    let mut out: Vec<Step> = Vec::new();
    let mut in_steps = false;
    let mut block: Option<(usize, String)> = None;
    for line in job {
        if let Some((indent, body)) = &mut block {
            if line.trim().is_empty() || line.len() - line.trim_start().len() >= *indent {
                body.push_str(line.get(*indent..).unwrap_or(""));
                body.push('\n');
                continue;
            }
            out.last_mut().unwrap().run = Some(std::mem::take(body));
            block = None;
        }
        if line.trim() == "steps:" {
            in_steps = true;
            continue;
        }
        if !in_steps {
            continue;
        }
        let item = line.strip_prefix("      - ");
        if item.is_some() {
            out.push(Step::default());
        }
        let entry = item.unwrap_or(line).trim();
        let Some((key, value)) = entry.split_once(':') else {
            continue;
        };
        let (key, value) = (key.trim(), value.trim());
        let step = out.last_mut().expect("a step");
        match key {
            "run" if value == "|" => block = Some((10, String::new())),
            "run" => step.run = Some(value.to_string()),
            "uses" => step.uses = Some(value.to_string()),
            "with" | "if" => {}
            _ if !value.is_empty() => step.with.push((key.to_string(), value.to_string())),
            _ => {}
        }
    }
    if let Some((_, body)) = block {
        out.last_mut().unwrap().run = Some(body);
    }
    out
}

/// The values of `shard: [1, 2, …]` in the sweep job's matrix.
fn shards(sweep_job: &[&str]) -> Vec<usize> {
    let list = sweep_job
        .iter()
        .find_map(|l| l.trim().strip_prefix("shard: ["))
        .expect("the sweep job has a `shard: [...]` matrix");
    list.trim_end_matches(']')
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect()
}

/// The steps that run odoless (the others install the downloaded binary).
fn commands(steps: &[Step]) -> Vec<&str> {
    steps
        .iter()
        .filter_map(|s| s.run.as_deref())
        .filter(|r| r.contains("odoless ") && !r.contains("bin/odoless"))
        .collect()
}

/// A script of the workflow with the expressions GitHub substitutes, for shard `k` of `n`.
fn substitute(script: &str, k: usize, n: usize) -> String {
    let s = script
        .replace("${{ matrix.shard }}", &k.to_string())
        .replace("${{ strategy.job-total }}", &n.to_string());
    assert!(
        !s.contains("${{"),
        "an expression the test does not know: {s}"
    );
    s
}

/// Runs a script with bash in `cwd`, the odoless under test first on PATH and the sweep's grid
/// in the environment as the workflow's `env:` would give it.
fn bash(script: &str, cwd: &Path, env: &[(&str, String)]) -> Output {
    let bin = Path::new(env!("CARGO_BIN_EXE_odoless")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let o = Command::new("bash")
        .args(["-euo", "pipefail", "-c", script])
        .current_dir(cwd)
        .env("PATH", path)
        .envs(env.iter().map(|(k, v)| (*k, v.as_str())))
        .output()
        .unwrap();
    assert!(o.status.success(), "{script}\n{}", text(&o));
    o
}

/// The ranking's rows in rank order, each without its rank and wall time (which breaks ties
/// and differs from run to run): passed, ATE and the parameters.
fn ranking(stdout: &str) -> Vec<String> {
    stdout
        .lines()
        .skip_while(|l| !l.trim_start().starts_with("rank"))
        .skip(1)
        .map(|l| {
            let cols: Vec<&str> = l.split_whitespace().collect();
            let mut kept: Vec<&str> = cols[1..5].to_vec();
            kept.extend(cols.iter().skip(6));
            kept.join(" ")
        })
        .collect()
}

#[test]
fn the_workflow_s_sharded_sweep_merges_to_the_unsharded_ranking() {
    let workflow = std::fs::read_to_string(root().join(WORKFLOW)).unwrap();
    for key in ["SWEEP_SCENARIOS:", "SWEEP_GRID:"] {
        assert!(
            workflow.lines().any(|l| l.starts_with(&format!("  {key}"))),
            "{WORKFLOW} sets no {key} in its env"
        );
    }
    let sweep_job = job(&workflow, "sweep");
    let shard_list = shards(&sweep_job);
    let n = shard_list.len();
    assert!(n >= 2, "{shard_list:?}");
    assert_eq!(shard_list, (1..=n).collect::<Vec<_>>(), "shards 1..=N");
    let sweep_steps = steps(&sweep_job);
    let rank_steps = steps(&job(&workflow, "rank"));
    let upload = sweep_steps
        .iter()
        .find(|s| {
            s.uses
                .as_deref()
                .is_some_and(|u| u.contains("upload-artifact"))
        })
        .expect("the sweep job uploads its shard");
    let download = rank_steps
        .iter()
        .find(|s| s.with("pattern").is_some())
        .expect("the rank job downloads the shards by a pattern");
    let pattern = download.with("pattern").unwrap();
    let prefix = pattern.strip_suffix('*').expect("a `prefix*` pattern");
    let into = download.with("path").expect("the shards' download folder");

    // The cheapest grid there is: 2 parameter sets × 2 seeds of a goal that cannot be reached,
    // every run ending at its first plan.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ci_recipe");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let env = [
        (
            "SWEEP_SCENARIOS",
            root()
                .join("scenarios/unreachable.toml")
                .display()
                .to_string(),
        ),
        (
            "SWEEP_GRID",
            "--param planner.safety_margin_m=0.02,0.03 --seeds 2".to_string(),
        ),
        (
            "GITHUB_STEP_SUMMARY",
            dir.join("summary.md").display().to_string(),
        ),
    ];
    let sweep_commands = commands(&sweep_steps);
    assert!(
        sweep_commands.iter().any(|c| c.contains("--shard")),
        "{sweep_commands:?}"
    );
    for k in 1..=n {
        for c in &sweep_commands {
            bash(&substitute(c, k, n), &dir, &env);
        }
        // The artifact: the uploaded folder, downloaded by the rank job into `into/NAME`.
        let name = substitute(upload.with("name").unwrap(), k, n);
        assert!(name.starts_with(prefix), "{name} does not match {pattern}");
        let from = dir.join(substitute(upload.with("path").unwrap(), k, n));
        let to = dir.join(into).join(&name);
        std::fs::create_dir_all(&to).unwrap();
        for f in std::fs::read_dir(&from).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
        }
    }
    let rank_commands = commands(&rank_steps);
    assert_eq!(rank_commands.len(), 1, "{rank_commands:?}");
    bash(&substitute(rank_commands[0], 0, n), &dir, &env);
    let merged = std::fs::read_to_string(dir.join("ranking.txt")).unwrap();
    assert!(
        merged.contains(&format!("merged 4 runs from {n} files")),
        "{merged}"
    );
    let summary = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(summary.contains("parameters"), "{summary}");

    let whole = bash(
        "odoless sweep $SWEEP_SCENARIOS $SWEEP_GRID --out whole",
        &dir,
        &env,
    );
    let whole = String::from_utf8_lossy(&whole.stdout).to_string();
    let (a, b) = (ranking(&merged), ranking(&whole));
    assert_eq!(a.len(), 2, "{merged}");
    // The same rows in the same order by success and ATE; ties in both are ordered by wall time,
    // which differs between the two sweeps, so the rows are also compared as sets.
    let figures = |rows: &[String]| -> Vec<String> {
        rows.iter()
            .map(|r| r.split_whitespace().take(4).collect::<Vec<_>>().join(" "))
            .collect()
    };
    assert_eq!(figures(&a), figures(&b), "{merged}\nvs\n{whole}");
    let sorted = |mut v: Vec<String>| {
        v.sort();
        v
    };
    assert_eq!(sorted(a), sorted(b), "{merged}\nvs\n{whole}");
    // Every column up to the simulated time (the wall time and the error follow it).
    let csv = |p: PathBuf| -> Vec<String> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| l.split(',').take(12).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(
        csv(dir.join("out/sweep/runs.csv")),
        csv(dir.join("whole/runs.csv")),
        "the merged table lists the unsharded sweep's runs in its order"
    );
}

#[test]
fn every_odoless_command_in_the_workflow_exists_with_its_options() {
    let workflow = std::fs::read_to_string(root().join(WORKFLOW)).unwrap();
    let mut checked = 0;
    for job_name in ["build", "suite", "sweep", "rank"] {
        for script in steps(&job(&workflow, job_name))
            .iter()
            .filter_map(|s| s.run.as_deref())
        {
            for line in script.lines() {
                let Some(at) = line
                    .find("odoless ")
                    .filter(|_| !line.contains("bin/odoless"))
                else {
                    continue;
                };
                let words: Vec<&str> = line[at + "odoless ".len()..].split_whitespace().collect();
                let sub: Vec<&str> = words
                    .iter()
                    .take_while(|w| w.chars().all(|c| c.is_ascii_lowercase()))
                    .copied()
                    .collect();
                assert!(!sub.is_empty(), "{line}");
                let o = Command::new(env!("CARGO_BIN_EXE_odoless"))
                    .args(&sub)
                    .arg("--help")
                    .output()
                    .unwrap();
                assert!(o.status.success(), "odoless {sub:?}: {}", text(&o));
                let help = String::from_utf8_lossy(&o.stdout);
                for flag in words.iter().filter(|w| w.starts_with("--")) {
                    assert!(
                        help.contains(&format!("{flag} ")) || help.contains(&format!("{flag}\n")),
                        "`odoless {}` has no {flag}\n{help}",
                        sub.join(" ")
                    );
                }
                checked += 1;
            }
        }
    }
    // The sweep's grid, given in the workflow's env.
    let grid = workflow
        .lines()
        .find_map(|l| l.strip_prefix("  SWEEP_GRID:"))
        .expect("SWEEP_GRID in the env");
    let o = Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args(["sweep", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    for flag in grid.split_whitespace().filter(|w| w.starts_with("--")) {
        assert!(
            help.contains(&format!("{flag} ")),
            "`odoless sweep` has no {flag}"
        );
    }
    // The suite, a shard and the merge.
    assert!(checked >= 3, "{checked} odoless commands in {WORKFLOW}");
    assert!(
        workflow.contains("--junit"),
        "the suite writes its JUnit report"
    );
    assert!(workflow.contains("odoless sweep merge"));
}

//! A Python environment for the tests that check our output with a third-party Python
//! package from PyPI: a venv under the target directory, built once per package set and
//! reused. It needs `python3` (3.8 or later, with `venv` and `pip`) and PyPI; if any of that is
//! missing the test fails with the reason — it never skips silently. `ODOLESS_PYTHON`
//! overrides the interpreter.

use std::path::PathBuf;
use std::process::Command;

/// The python of the venv `name` with `packages` installed (pinned versions, `pkg==x.y.z`),
/// created on first use. A venv is only used once its marker file names the same packages, so
/// an interrupted setup is redone.
pub fn venv_python(name: &str, packages: &[&str]) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let py = dir.join("bin/python");
    let marker = dir.join("odoless-ready");
    let wanted = packages.join("\n");
    if py.exists() && std::fs::read_to_string(&marker).is_ok_and(|m| m == wanted) {
        return py;
    }
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(env!("CARGO_TARGET_TMPDIR")).expect("create the test tmp dir");
    let base = std::env::var("ODOLESS_PYTHON").unwrap_or_else(|_| "python3".into());
    run_setup(
        Command::new(&base).args(["-m", "venv"]).arg(&dir),
        "create a venv",
    );
    run_setup(
        Command::new(&py)
            .args([
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "--quiet",
            ])
            .args(packages),
        &format!("pip install {} (needs PyPI)", packages.join(" ")),
    );
    std::fs::write(&marker, wanted).expect("write the venv marker");
    py
}

fn run_setup(cmd: &mut Command, what: &str) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("Python test setup: cannot {what}: {e}"));
    assert!(
        out.status.success(),
        "Python test setup: cannot {what}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

//! What a command printed, for the tests' failure messages.

use std::process::Output;

/// A command's exit code, stdout and stderr, to show when an assertion on it fails.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

//! Progress of long work on stderr: a bar on a terminal; off one (a CI log, a pipe), a line
//! now and then, so that a job is never silent for long. The command prints its own line per
//! finished scenario or run off a terminal ([`Progress::done`]).

use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// How often a long job prints a line off a terminal.
pub const LINE_EVERY: Duration = Duration::from_secs(10);

/// Whether stderr is a terminal (a bar) or not (lines).
pub fn on_terminal() -> bool {
    std::io::stderr().is_terminal()
}

/// One job's progress.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    lines: bool,
    label: String,
    last_line: Instant,
}

impl Progress {
    /// Progress of `label` over `total` steps: on a terminal a bar drawn with `template`
    /// (indicatif's; `{prefix}` is the label), off one a line every [`LINE_EVERY`].
    pub fn new(label: &str, total: u64, template: &str) -> Self {
        let terminal = on_terminal();
        let bar = terminal.then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(template)
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            b.set_prefix(label.to_string());
            b
        });
        Self {
            bar,
            lines: !terminal,
            label: label.to_string(),
            last_line: Instant::now(),
        }
    }

    /// No progress at all (the output is for a program).
    pub fn hidden() -> Self {
        Self {
            bar: None,
            lines: false,
            label: String::new(),
            last_line: Instant::now(),
        }
    }

    /// Moves to `pos` of the total; `message` says where that is (the bar's message, or the
    /// line when one is due).
    pub fn set(&mut self, pos: u64, message: impl FnOnce() -> String) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
            b.set_message(message());
        } else if self.lines && self.last_line.elapsed() >= LINE_EVERY {
            self.last_line = Instant::now();
            errln!("{}: {}", self.label, message());
        }
    }

    /// Sets the total.
    pub fn set_total(&mut self, total: u64) {
        if let Some(b) = &self.bar {
            b.set_length(total);
        }
    }

    /// The job is over, early or not: the bar goes to 100 % and stays, with `message`.
    pub fn finish(self, message: String) {
        if let Some(b) = self.bar {
            b.set_position(b.length().unwrap_or(0));
            b.finish_with_message(message);
        }
    }

    /// A line for a finished part (a scenario, a run of a sweep): off a terminal only, where no
    /// bar shows it.
    pub fn done(line: std::fmt::Arguments<'_>) {
        if !on_terminal() {
            errln!("{line}");
        }
    }
}

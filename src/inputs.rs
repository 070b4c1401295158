//! Inputs given on the command line as files or folders of them (a suite of scenarios, a set
//! of benchmark maps): one expansion, so that every command reads a folder the same way.

use std::path::{Path, PathBuf};

/// Why a folder of inputs could not be expanded.
#[derive(Debug, thiserror::Error)]
pub enum InputsError {
    /// The folder could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The folder holds no input of the kind asked for.
    #[error("{path}: a folder with no {what} in it")]
    Empty {
        /// The folder.
        path: PathBuf,
        /// What was looked for, e.g. `*.toml scenario file`.
        what: &'static str,
    },
}

/// Files are kept as given; each folder becomes its files that `wanted` accepts, in name
/// order. A folder with none of them is an error (`what` names them in it): a folder named
/// like a file, `suite.toml/`, must not pass for an empty suite.
pub fn expand_folders(
    paths: &[PathBuf],
    wanted: impl Fn(&Path) -> bool,
    what: &'static str,
) -> Result<Vec<PathBuf>, InputsError> {
    let mut out = Vec::new();
    for p in paths {
        if !p.is_dir() {
            out.push(p.clone());
            continue;
        }
        let io = |source| InputsError::Io {
            path: p.clone(),
            source,
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(p).map_err(io)? {
            let f = entry.map_err(io)?.path();
            if wanted(&f) {
                files.push(f);
            }
        }
        if files.is_empty() {
            return Err(InputsError::Empty {
                path: p.clone(),
                what,
            });
        }
        files.sort();
        out.extend(files);
    }
    Ok(out)
}

/// Whether `path` ends in `.ext`.
pub fn has_extension(path: &Path, ext: &str) -> bool {
    path.extension().is_some_and(|x| x == ext)
}

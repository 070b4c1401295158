//! A command's outputs: checked before the work starts, every error naming its path, and a
//! reused output folder cleared of the files the command owns, so that nothing an earlier
//! command left there can be read as this one's.

use std::io::ErrorKind;
use std::path::{Path, PathBuf};

/// An output that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct OutputError {
    /// The file or folder.
    pub path: PathBuf,
    /// What the OS said.
    #[source]
    pub source: std::io::Error,
}

/// The error of an operation on `path`, for `map_err`.
pub fn at(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError {
        path: path.to_path_buf(),
        source,
    }
}

fn refused(path: &Path, kind: ErrorKind, why: &str) -> OutputError {
    OutputError {
        path: path.to_path_buf(),
        source: std::io::Error::new(kind, why),
    }
}

/// Makes `dir` an output folder, before the work: it is created if need be, must take a new
/// file, and the files named in `owned` that an earlier run left in it are removed (a run
/// that writes fewer of them, or fails, leaves none of the old ones behind).
pub fn prepare_dir(dir: &Path, owned: &[&str]) -> Result<(), OutputError> {
    if dir.exists() && !dir.is_dir() {
        return Err(refused(
            dir,
            ErrorKind::AlreadyExists,
            "exists and is not a folder",
        ));
    }
    std::fs::create_dir_all(dir).map_err(at(dir))?;
    let probe = dir.join(".odoless-write-check");
    std::fs::File::create(&probe).map_err(at(dir))?;
    std::fs::remove_file(&probe).map_err(at(&probe))?;
    for name in owned {
        let stale = dir.join(name);
        match std::fs::remove_file(&stale) {
            Err(e) if e.kind() != ErrorKind::NotFound => return Err(at(&stale)(e)),
            _ => {}
        }
    }
    Ok(())
}

/// Checks, before the work, that `file` can be written: it is not a folder, its folder exists
/// (it is created if need be) and takes the file. An existing file is left as it is.
pub fn check_file(file: &Path) -> Result<(), OutputError> {
    if file.is_dir() {
        return Err(refused(file, ErrorKind::AlreadyExists, "is a folder"));
    }
    if let Some(parent) = file.parent().filter(|p| !p.as_os_str().is_empty()) {
        if parent.exists() && !parent.is_dir() {
            return Err(refused(
                parent,
                ErrorKind::AlreadyExists,
                "exists and is not a folder",
            ));
        }
        std::fs::create_dir_all(parent).map_err(at(parent))?;
    }
    let existed = file.exists();
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(file)
        .map_err(at(file))?;
    if !existed {
        std::fs::remove_file(file).map_err(at(file))?;
    }
    Ok(())
}

/// Writes `bytes` to `path`.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), OutputError> {
    std::fs::write(path, bytes).map_err(at(path))
}

/// Saves a figure (framed, titled, with its legend) to `path` (the format from its extension);
/// returns its size.
pub fn save_picture(
    figure: &crate::picture::Figure,
    path: &Path,
) -> Result<PictureSize, OutputError> {
    let image = figure.render();
    image
        .save(path)
        .map_err(|e| at(path)(std::io::Error::other(e)))?;
    Ok(PictureSize {
        px_per_m: figure.canvas.px_per_m(),
        width_px: image.width(),
        height_px: image.height(),
    })
}

/// The scale and size a picture was drawn at, for the report beside it: large maps are drawn
/// large rather than silently shrunk.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PictureSize {
    /// Pixels per metre of the plot.
    pub px_per_m: f64,
    /// The whole picture's width, px.
    pub width_px: u32,
    /// The whole picture's height, px.
    pub height_px: u32,
}

/// Serialises `value` as pretty JSON (with a final newline) into `path`.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), OutputError> {
    let json = serde_json::to_string_pretty(value).map_err(|e| at(path)(e.into()))?;
    write(path, json + "\n")
}

/// Serialises `value` as TOML into `path`.
pub fn write_toml(path: &Path, value: &impl serde::Serialize) -> Result<(), OutputError> {
    let text = toml::to_string(value).map_err(|e| at(path)(std::io::Error::other(e)))?;
    write(path, text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_is_checked_and_cleared_of_owned_files_only() {
        let d = std::env::temp_dir().join(format!("odoless-output-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        prepare_dir(&d, &[]).unwrap();
        std::fs::write(d.join("mine.txt"), "old").unwrap();
        std::fs::write(d.join("yours.txt"), "keep").unwrap();
        prepare_dir(&d, &["mine.txt", "absent.txt"]).unwrap();
        assert!(!d.join("mine.txt").exists());
        assert!(d.join("yours.txt").exists());
        // A file where a folder should be, a folder where a file should be: named errors.
        let file = d.join("yours.txt");
        let e = prepare_dir(&file, &[]).unwrap_err().to_string();
        assert!(e.contains("yours.txt") && e.contains("not a folder"), "{e}");
        let e = check_file(&d).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        let e = check_file(&file.join("x.json")).unwrap_err().to_string();
        assert!(e.contains("yours.txt"), "{e}");
        // A file that can be written is not left behind by the check.
        check_file(&d.join("sub/new.json")).unwrap();
        assert!(!d.join("sub/new.json").exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}

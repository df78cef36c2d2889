//! File IO at the boundary of koopcert: the one crash-safe writer every
//! output goes through ([`write_atomic`], [`temp_path`] + [`commit`] for
//! files another library writes), the one model loader ([`load_model`]) and
//! its writer ([`save_model`]), and the model file format itself
//! ([`model`]: the serde structs of `model.json`, their conversions to and
//! from the in-memory [`symbolic::model::Model`], [`model::MODEL_FORMAT`]
//! and [`model::validate`]).
//!
//! A reader of an output folder must see each file either absent, in its
//! previous version, or complete — never torn — even if the process is killed
//! (SIGKILL) or the machine loses power mid-write. The recipe: write a hidden
//! temporary file in the *same* directory (so the rename cannot cross file
//! systems), fsync it, rename it over the target (atomic on POSIX), then fsync
//! the directory so the rename itself is durable.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

pub mod model;

use model::ModelFile;
use symbolic::model::Model;
use symbolic::nn::ShapeError;

/// What went wrong reading or writing a file; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A JSON file did not parse (serde's message names the field).
    #[error("{path}:{line}:{column}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// Line (1-based).
        line: usize,
        /// Column (1-based).
        column: usize,
        /// serde's message.
        message: String,
    },
    /// A folder was given where a model file was expected.
    #[error("{path}: a folder, not a model file{hint}")]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Which file in or near it the user may have meant (may be empty).
        hint: String,
    },
    /// A model file parsed but its shapes or names are wrong (the source
    /// names the field, e.g. `lifted.k_d` or `system.states[0]`).
    #[error("{path}: {source}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// The field and what is wrong with it.
        source: ShapeError,
    },
}

impl IoError {
    /// Wrap an I/O error with its path.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        IoError::Io {
            path: path.into(),
            source,
        }
    }

    /// Wrap a serde_json error with its path.
    pub fn json(path: impl Into<PathBuf>, e: &serde_json::Error) -> Self {
        IoError::Json {
            path: path.into(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        }
    }
}

/// Distinguishes temp files of concurrent writers inside one process.
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh temporary path next to `path`: `.NAME.tmpPID-N` (hidden, so a
/// listing of outputs can skip leftovers of a killed run).
pub fn temp_path(path: &Path) -> Result<PathBuf, IoError> {
    let name = path.file_name().ok_or_else(|| {
        IoError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path"),
        )
    })?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    Ok(parent_dir(path).join(format!(
        ".{}.tmp{}-{n}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

/// The folder holding `path` (`.` for a bare file name).
fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Make the already written temporary file `tmp` (from [`temp_path`])
/// durable and move it over `path`; removes `tmp` on failure. For files
/// another library writes itself (the plots).
pub fn commit(tmp: &Path, path: &Path) -> Result<(), IoError> {
    let result = (|| {
        std::fs::File::open(tmp)?.sync_all()?;
        std::fs::rename(tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(tmp);
        return Err(IoError::io(path, e));
    }
    sync_dir(&parent_dir(path));
    Ok(())
}

/// Write `bytes` to `path` atomically: hidden temp file in the same folder,
/// fsync, rename, fsync of the folder. Creates the folder if needed. On
/// failure the previous file (if any) is untouched and no temp file is left.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let dir = parent_dir(path);
    std::fs::create_dir_all(&dir).map_err(|e| IoError::io(&dir, e))?;
    let tmp = temp_path(path)?;
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(IoError::io(path, e));
    }
    sync_dir(&dir);
    Ok(())
}

/// Best effort: persist a rename. Not every platform can open a directory
/// (Windows cannot), and the data itself is already synced, so errors are
/// ignored.
fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Read a whole file; the error names it.
pub fn read(path: &Path) -> Result<Vec<u8>, IoError> {
    std::fs::read(path).map_err(|e| IoError::io(path, e))
}

/// Read a whole UTF-8 file; the error names it.
pub fn read_to_string(path: &Path) -> Result<String, IoError> {
    std::fs::read_to_string(path).map_err(|e| IoError::io(path, e))
}

/// Parse and validate model-file bytes that came from `path` (used only
/// to name the file in errors).
pub fn parse_model(path: &Path, bytes: &[u8]) -> Result<Model, IoError> {
    parse_model_file(path, bytes)?
        .try_into()
        .map_err(|source| IoError::Shape {
            path: path.to_path_buf(),
            source,
        })
}

/// Parse model-file bytes that came from `path` into the file struct,
/// without validating them (JSON errors only, with line and column); see
/// [`model::ModelFile::into_model_unchecked`]. Every other reader uses
/// [`parse_model`].
pub fn parse_model_file(path: &Path, bytes: &[u8]) -> Result<ModelFile, IoError> {
    serde_json::from_slice(bytes).map_err(|e| IoError::json(path, &e))
}

/// Read and validate a model file; returns the model and its exact bytes
/// (the certificate copies and hashes the bytes, not a re-serialisation).
/// Errors name the file, and the line or the field.
pub fn load_model(path: &Path) -> Result<(Model, Vec<u8>), IoError> {
    if path.is_dir() {
        return Err(IoError::Folder {
            path: path.to_path_buf(),
            hint: folder_hint(path),
        });
    }
    let bytes = read(path)?;
    let model = parse_model(path, &bytes)?;
    Ok((model, bytes))
}

/// What a folder given for a model file holds, said to the user: a run's
/// or a certificate's folder has its `model.json`; a generated controller
/// crate was emitted from one (no silent guess: the user passes the file).
fn folder_hint(dir: &Path) -> String {
    let model = dir.join("model.json");
    if model.is_file() {
        format!("; its model file is {}", model.display())
    } else if dir.join("Cargo.toml").is_file() && dir.join("src").is_dir() {
        "; it looks like a generated controller crate: pass the model.json of the run that emitted it (RUN/model.json)".to_string()
    } else {
        String::new()
    }
}

/// The bytes of `model` as a model file: pretty JSON and a final newline
/// (deterministic: the model holds no hash maps), through [`ModelFile`].
pub fn model_bytes(model: &Model) -> Result<Vec<u8>, serde_json::Error> {
    let mut text = serde_json::to_string_pretty(&ModelFile::from(model))?;
    text.push('\n');
    Ok(text.into_bytes())
}

/// Write `model` to `path` atomically as [`model_bytes`]; returns the bytes
/// written, so a caller can pass them on instead of reading the file back.
pub fn save_model(path: &Path, model: &Model) -> Result<Vec<u8>, IoError> {
    let bytes = model_bytes(model).map_err(|e| IoError::json(path, &e))?;
    write_atomic(path, &bytes)?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<std::ffi::OsString> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn replaces_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(names(dir.path()), ["a.json"]);
    }

    #[test]
    fn creates_the_folder() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x/y/a.txt");
        write_atomic(&p, b"one").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"one");
    }

    #[test]
    fn a_failing_rename_keeps_the_old_file_and_leaves_no_temp() {
        // renaming a file over a non-empty directory fails on every platform
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("old"), b"old").unwrap();
        let e = write_atomic(&target, b"new").unwrap_err();
        assert!(e.to_string().contains("out"), "{e}");
        assert_eq!(std::fs::read(target.join("old")).unwrap(), b"old");
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn loader_errors_name_the_file_and_the_line_or_field() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.json");
        let e = load_model(&missing).unwrap_err().to_string();
        assert!(e.contains("missing.json"), "{e}");
        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, b"{\n}").unwrap();
        let e = load_model(&bad).unwrap_err();
        assert!(matches!(e, IoError::Json { line: 2, .. }), "{e}");
        let e = e.to_string();
        assert!(e.contains("bad.json:2:") && e.contains("`format`"), "{e}");
    }

    #[test]
    fn a_folder_for_a_model_file_says_what_the_folder_holds() {
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain");
        std::fs::create_dir(&plain).unwrap();
        let e = load_model(&plain).unwrap_err();
        assert!(matches!(e, IoError::Folder { .. }), "{e}");
        assert!(
            e.to_string().ends_with("plain: a folder, not a model file"),
            "{e}"
        );
        let run = dir.path().join("run");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(run.join("model.json"), b"{}").unwrap();
        let e = load_model(&run).unwrap_err().to_string();
        assert!(
            e.ends_with(&format!(
                "; its model file is {}",
                run.join("model.json").display()
            )),
            "{e}"
        );
        let krate = dir.path().join("controller");
        std::fs::create_dir_all(krate.join("src")).unwrap();
        std::fs::write(krate.join("Cargo.toml"), b"").unwrap();
        let e = load_model(&krate).unwrap_err().to_string();
        assert!(
            e.contains("generated controller crate") && e.contains("model.json"),
            "{e}"
        );
    }

    #[test]
    fn a_saved_model_loads_back_byte_for_byte_and_a_bad_shape_names_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("model.json");
        let mut m = test_support::synthetic_model(&test_support::benchmark_sized_specs()[0]);
        let bytes = save_model(&p, &m).unwrap();
        let (back, read) = load_model(&p).unwrap();
        assert_eq!((back, read), (m.clone(), bytes));
        m.lifted.k_d.pop();
        save_model(&p, &m).unwrap();
        let e = load_model(&p).unwrap_err();
        assert!(matches!(e, IoError::Shape { .. }), "{e}");
        let e = e.to_string();
        assert!(e.contains("model.json") && e.contains("lifted.k_d"), "{e}");
    }
}

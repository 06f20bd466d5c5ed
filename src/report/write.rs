//! Atomic output folders: every file is written into a fresh temporary sibling folder, which
//! then replaces the target in two renames. An interrupted run leaves either the previous
//! complete output or none, never a mix.

use std::fs;
use std::path::{Path, PathBuf};

use super::ReportError;

fn io(path: &Path, e: std::io::Error) -> ReportError {
    ReportError::Io { path: path.display().to_string(), message: e.to_string() }
}

/// Writes `files` (relative path, bytes) as the folder `dir`, replacing it atomically.
pub fn write_folder(dir: &Path, files: &[(String, Vec<u8>)]) -> Result<(), ReportError> {
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or(PathBuf::from("."), Path::to_path_buf);
    fs::create_dir_all(&parent).map_err(|e| io(&parent, e))?;
    let name = dir.file_name().map_or("out".into(), |n| n.to_string_lossy().to_string());
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    for (rel, bytes) in files {
        let path = tmp.join(rel);
        if let Some(p) = path.parent() {
            fs::create_dir_all(p).map_err(|e| io(p, e))?;
        }
        fs::write(&path, bytes).map_err(|e| io(&path, e))?;
    }
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    if dir.exists() {
        fs::rename(dir, &old).map_err(|e| io(dir, e))?;
    }
    fs::rename(&tmp, dir).map_err(|e| io(dir, e))?;
    if old.exists() {
        fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_folder_replaces_previous_output_completely() {
        let base = tempfile::tempdir().expect("tempdir");
        let dir = base.path().join("out").join("study");
        write_folder(
            &dir,
            &[("a.txt".into(), b"1".to_vec()), ("figures/x.svg".into(), b"<svg/>".to_vec())],
        )
        .expect("first");
        write_folder(&dir, &[("b.txt".into(), b"2".to_vec())]).expect("second");
        assert!(!dir.join("a.txt").exists(), "stale file from the previous run survived");
        assert_eq!(fs::read(dir.join("b.txt")).expect("read"), b"2");
        let leftovers: Vec<_> = fs::read_dir(dir.parent().expect("parent"))
            .expect("list")
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
            .collect();
        assert!(leftovers.is_empty(), "temporary folders left behind");
    }
}

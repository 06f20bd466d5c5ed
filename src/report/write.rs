//! Output folders that never destroy data. [`prepare`] runs before any simulation: it
//! decides whether the target may be written, creates a temporary sibling folder (which
//! proves the location is writable) and refuses anything else with the reason. After the
//! run, [`Staging::commit`] writes every file into the temporary folder and swaps it into
//! place in two renames, so an interrupted run leaves either the previous complete output or
//! none.
//!
//! The rule: squall writes a folder that does not exist yet, or replaces a folder that it
//! wrote itself — one whose `run.json` says squall wrote it and whose every entry is one of
//! the files that `run.json` lists (or, for outputs of versions that did not list them, one
//! of squall's own file names). An empty folder is written only with `force`. Anything else
//! — a file, a folder with other contents, the current folder or one above it, a symbolic
//! link — is refused before anything is touched.

use std::fs;
use std::path::{Path, PathBuf};

use super::ReportError;

fn io(path: &Path, e: std::io::Error) -> ReportError {
    ReportError::Io { path: path.display().to_string(), message: e.to_string() }
}

fn refused(path: &Path, why: impl Into<String>) -> ReportError {
    ReportError::Refused { path: path.display().to_string(), reason: why.into() }
}

/// Files squall writes, for output folders of versions whose run.json lists no files.
fn is_known_output(rel: &str) -> bool {
    matches!(
        rel,
        "summary.json" | "design.json" | "run.json" | "samples.csv" | "report.md" | "figures"
    ) || (rel.starts_with("figures/") && rel.ends_with(".svg") && !rel[8..].contains('/'))
}

/// Every entry under `dir`, as relative paths with `/` separators (folders included).
fn entries(dir: &Path) -> Result<Vec<String>, ReportError> {
    let mut out = Vec::new();
    let mut stack = vec![(dir.to_path_buf(), String::new())];
    while let Some((path, prefix)) = stack.pop() {
        for e in fs::read_dir(&path).map_err(|e| io(&path, e))? {
            let e = e.map_err(|e| io(&path, e))?;
            let name = e.file_name().to_string_lossy().to_string();
            let rel = if prefix.is_empty() { name } else { format!("{prefix}/{name}") };
            let ft = e.file_type().map_err(|err| io(&e.path(), err))?;
            if ft.is_dir() {
                stack.push((e.path(), rel.clone()));
            }
            out.push(rel);
        }
    }
    out.sort();
    Ok(out)
}

/// Why squall may not replace the existing folder `dir`, or None when it may.
fn foreign_contents(dir: &Path, force: bool) -> Result<Option<String>, ReportError> {
    let all = entries(dir)?;
    if all.is_empty() {
        return Ok((!force).then(|| {
            "is an existing empty folder that squall did not write; pass --force to write into it"
                .to_string()
        }));
    }
    let run_json = dir.join("run.json");
    let listed: Option<Vec<String>> = fs::read(&run_json)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .filter(|v| v.get("squall_version").is_some())
        .map(|v| {
            v.get("files")
                .and_then(|f| f.as_array())
                .map(|f| f.iter().filter_map(|x| x.as_str().map(String::from)).collect())
                .unwrap_or_default()
        });
    let Some(listed) = listed else {
        return Ok(Some(
            "exists and is not an output folder of squall (no run.json written by squall); \
             choose a new folder"
                .into(),
        ));
    };
    let ours = |rel: &str| {
        if listed.is_empty() {
            is_known_output(rel)
        } else {
            listed.iter().any(|f| f == rel || f.starts_with(&format!("{rel}/")))
        }
    };
    let foreign: Vec<&String> = all.iter().filter(|rel| !ours(rel)).collect();
    if foreign.is_empty() {
        return Ok(None);
    }
    let shown: Vec<&str> = foreign.iter().take(5).map(|s| s.as_str()).collect();
    Ok(Some(format!(
        "is an earlier squall output but also holds {} other entr{} ({}{}), which replacing it \
         would delete; move them or choose a new folder",
        foreign.len(),
        if foreign.len() == 1 { "y" } else { "ies" },
        shown.join(", "),
        if foreign.len() > 5 { ", …" } else { "" }
    )))
}

/// A prepared output: the target and the temporary folder the files go into first.
#[derive(Debug)]
pub struct Staging {
    dir: PathBuf,
    tmp: PathBuf,
    force: bool,
    committed: bool,
}

/// Checks that `dir` may be written and reserves a temporary sibling folder, before the run.
/// `cwd` is the current folder (the CLI's); `force` allows an existing empty folder.
pub fn prepare(dir: &Path, cwd: &Path, force: bool) -> Result<Staging, ReportError> {
    let name = match dir.file_name() {
        Some(n) if !dir.as_os_str().is_empty() => n.to_string_lossy().to_string(),
        _ => return Err(refused(dir, "is the current folder or one above it; give a new folder")),
    };
    let abs = if dir.is_absolute() { dir.to_path_buf() } else { cwd.join(dir) };
    match fs::symlink_metadata(dir) {
        Ok(m) if m.file_type().is_symlink() => {
            return Err(refused(dir, "is a symbolic link; give the folder itself"));
        }
        Ok(m) if !m.is_dir() => {
            return Err(refused(dir, "is an existing file, not an output folder"));
        }
        Ok(_) => {
            let canon = fs::canonicalize(&abs).map_err(|e| io(dir, e))?;
            let here = fs::canonicalize(cwd).map_err(|e| io(cwd, e))?;
            if here.starts_with(&canon) {
                return Err(refused(
                    dir,
                    "is the current folder or one above it; give a new folder",
                ));
            }
            if let Some(why) = foreign_contents(dir, force)? {
                return Err(refused(dir, why));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io(dir, e)),
    }
    let parent = abs.parent().map_or(PathBuf::from("."), Path::to_path_buf);
    fs::create_dir_all(&parent).map_err(|e| io(&parent, e))?;
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    fs::create_dir(&tmp).map_err(|e| io(&tmp, e))?;
    // Creating a folder can succeed where writing a file does not (quota, odd mounts).
    let probe = tmp.join(".probe");
    let staged = Staging { dir: abs, tmp, force, committed: false };
    fs::write(&probe, b"").map_err(|e| io(&probe, e))?;
    fs::remove_file(&probe).map_err(|e| io(&probe, e))?;
    Ok(staged)
}

impl Staging {
    /// The target folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes `files` (relative path, bytes) and swaps the folder into place.
    pub fn commit(mut self, files: &[(String, Vec<u8>)]) -> Result<(), ReportError> {
        for (rel, bytes) in files {
            let path = self.tmp.join(rel);
            if let Some(p) = path.parent() {
                fs::create_dir_all(p).map_err(|e| io(p, e))?;
            }
            fs::write(&path, bytes).map_err(|e| io(&path, e))?;
        }
        let name = self.dir.file_name().map_or("out".into(), |n| n.to_string_lossy().to_string());
        let old = self.tmp.with_file_name(format!(".{name}.old-{}", std::process::id()));
        if self.dir.exists() {
            // Checked again: the folder may have changed while the study ran.
            if let Some(why) = foreign_contents(&self.dir, self.force)? {
                return Err(refused(&self.dir, why));
            }
            fs::rename(&self.dir, &old).map_err(|e| io(&self.dir, e))?;
        }
        fs::rename(&self.tmp, &self.dir).map_err(|e| io(&self.dir, e))?;
        self.committed = true;
        if old.exists() {
            fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_json(files: &[&str]) -> Vec<u8> {
        serde_json::to_vec(&serde_json::json!({"squall_version": "0", "files": files}))
            .expect("json")
    }

    fn write(dir: &Path, files: &[(&str, &[u8])]) {
        let owned: Vec<(String, Vec<u8>)> =
            files.iter().map(|(n, b)| (n.to_string(), b.to_vec())).collect();
        prepare(dir, dir.parent().expect("parent"), false)
            .expect("prepare")
            .commit(&owned)
            .expect("commit");
    }

    fn leftovers(parent: &Path) -> Vec<String> {
        fs::read_dir(parent)
            .expect("list")
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().to_string())
            .filter(|n| n.starts_with('.'))
            .collect()
    }

    #[test]
    fn a_folder_squall_wrote_is_replaced_completely() {
        let base = tempfile::tempdir().expect("tempdir");
        let dir = base.path().join("out").join("study");
        let files = ["a.txt", "figures/x.svg", "run.json"];
        write(
            &dir,
            &[("a.txt", b"1"), ("figures/x.svg", b"<svg/>"), ("run.json", &run_json(&files))],
        );
        write(&dir, &[("b.txt", b"2"), ("run.json", &run_json(&["b.txt", "run.json"]))]);
        assert!(!dir.join("a.txt").exists(), "stale file from the previous run survived");
        assert_eq!(fs::read(dir.join("b.txt")).expect("read"), b"2");
        assert!(leftovers(&base.path().join("out")).is_empty(), "temporary folders left");
    }

    #[test]
    fn foreign_folders_files_and_the_current_folder_are_refused_untouched() {
        let base = tempfile::tempdir().expect("tempdir");
        let cwd = base.path();
        // A user's folder.
        let user = cwd.join("studies");
        fs::create_dir(&user).expect("mkdir");
        fs::write(user.join("a.toml"), b"keep").expect("write");
        let e = prepare(&user, cwd, true).expect_err("refused");
        assert!(e.to_string().contains("not an output folder of squall"), "{e}");
        // A squall output with a user's file added.
        let out = cwd.join("out");
        write(&out, &[("run.json", &run_json(&["run.json"]))]);
        fs::write(out.join("notes.txt"), b"mine").expect("write");
        let e = prepare(&out, cwd, false).expect_err("refused");
        assert!(e.to_string().contains("notes.txt"), "{e}");
        // A file, the current folder, a parent.
        let file = cwd.join("f.csv");
        fs::write(&file, b"data").expect("write");
        assert!(prepare(&file, cwd, false).is_err());
        assert!(prepare(Path::new("."), cwd, false).is_err());
        assert!(prepare(&cwd.join("sub").join(".."), cwd, false).is_err());
        assert!(prepare(cwd, cwd, false).is_err());
        // An empty folder needs --force.
        let empty = cwd.join("empty");
        fs::create_dir(&empty).expect("mkdir");
        assert!(prepare(&empty, cwd, false).is_err());
        drop(prepare(&empty, cwd, true).expect("forced"));
        // Nothing was touched, and no temporary folder is left.
        assert_eq!(fs::read(user.join("a.toml")).expect("read"), b"keep");
        assert_eq!(fs::read(out.join("notes.txt")).expect("read"), b"mine");
        assert_eq!(fs::read(&file).expect("read"), b"data");
        assert!(leftovers(cwd).is_empty(), "{:?}", leftovers(cwd));
    }
}

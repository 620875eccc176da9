//! An output folder (a fit's results, an export), written whole or not at all, and never at
//! the cost of files the tool did not write.
//!
//! The files go into a temporary folder beside the destination, `.fabricfit-tmp-PID-NAME`,
//! guarded by a sibling lock file (`….lock`, an OS file lock held while the process lives).
//! The finished folder then takes the destination's name in one step: a rename, or, where an
//! earlier fit's results stand there, an atomic exchange (Linux's `renameat2`; elsewhere two
//! renames), after which the earlier results are removed. A destination holding anything
//! but what the same command writes ([`Contents`]) is refused before any work. Temporary folders whose lock is
//! free (their process died) are removed by the next fit in the same folder.

use anyhow::{bail, Context, Result};
use fabric_data::image_io::TEMP_PREFIX;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// What a command writes into its folder, as paths relative to it: a folder holding
/// only these is that command's earlier output, which may be replaced.
pub struct Contents {
    /// What the folder is, for messages ("results", "export").
    pub what: &'static str,
    pub files: &'static [&'static str],
    /// Sub-folders (each checked the same way).
    pub dirs: &'static [&'static str],
}

/// A fit's results folder.
pub const FIT: Contents = Contents {
    what: "results",
    files: &[
        "params.json",
        "scene.json",
        "render.png",
        "compare.png",
        "lattice.png",
        "report.json",
    ],
    dirs: &[],
};

/// A stale temporary folder is removed only when its lock is free and older than this (a
/// fit that has just created its lock file may not hold the lock yet).
const STALE_AFTER: Duration = Duration::from_secs(10);

/// Refuse a destination the tool did not make: an existing file, or a folder with anything
/// but an earlier fit's results.
pub fn check_destination(out: &Path, kind: &Contents) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!(
            "cannot write the {} to {}: a file of that name exists",
            kind.what,
            out.display()
        );
    }
    if !is_earlier_output(out, out, kind)? {
        bail!(
            "{} exists and holds files fabricfit did not write: move them, or choose another output folder",
            out.display()
        );
    }
    Ok(())
}

fn is_earlier_output(root: &Path, dir: &Path, kind: &Contents) -> Result<bool> {
    for e in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let e = e.with_context(|| format!("cannot read {}", dir.display()))?;
        let path = e.path();
        let rel = path
            .strip_prefix(root)
            .ok()
            .and_then(|r| r.to_str())
            .map(|r| r.replace('\\', "/"));
        let Some(rel) = rel else { return Ok(false) };
        let Ok(t) = e.file_type() else {
            return Ok(false);
        };
        let ours = if t.is_file() {
            kind.files.contains(&rel.as_str())
        } else if t.is_dir() {
            kind.dirs.contains(&rel.as_str()) && is_earlier_output(root, &path, kind)?
        } else {
            false
        };
        if !ours {
            return Ok(false);
        }
    }
    // An empty folder loses nothing when it is replaced.
    Ok(true)
}

/// Write the results folder `out` with `fill` (which writes into the folder it is given),
/// creating the folder it goes in if needed.
pub fn write(out: &Path, kind: &Contents, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    check_destination(out, kind)?;
    let parent = crate::io::parent_dir(out);
    std::fs::create_dir_all(&parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    remove_stale(&parent);
    let name = out.file_name().and_then(|n| n.to_str()).unwrap_or("fit");
    let tmp = parent.join(format!("{TEMP_PREFIX}{}-{name}", std::process::id()));
    let lock_path = lock_path(&tmp);
    let lock = File::create(&lock_path)
        .with_context(|| format!("cannot write in {}", parent.display()))?;
    lock.lock()
        .with_context(|| format!("cannot lock {}", lock_path.display()))?;
    let result = (|| {
        std::fs::create_dir(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        fill(&tmp)
            .with_context(|| format!("cannot write the {} to {}", kind.what, out.display()))?;
        install(&tmp, out, kind)
    })();
    let _ = std::fs::remove_dir_all(&tmp);
    drop(lock);
    let _ = std::fs::remove_file(&lock_path);
    result
}

fn lock_path(tmp: &Path) -> PathBuf {
    let mut s = tmp.as_os_str().to_owned();
    s.push(".lock");
    PathBuf::from(s)
}

/// Put the finished folder `tmp` at `out`; earlier results there end up at `tmp`.
fn install(tmp: &Path, out: &Path, kind: &Contents) -> Result<()> {
    if !out.exists() {
        return std::fs::rename(tmp, out)
            .with_context(|| format!("cannot write {}", out.display()));
    }
    // Checked again just before the swap: only the same command's earlier output is replaced.
    check_destination(out, kind)?;
    exchange(tmp, out).with_context(|| format!("cannot replace {}", out.display()))
}

#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let ca = CString::new(a.as_os_str().as_bytes())?;
    let cb = CString::new(b.as_os_str().as_bytes())?;
    // SAFETY: both paths are valid NUL-terminated strings for the duration of the call.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    // File systems without RENAME_EXCHANGE: two renames.
    match e.raw_os_error() {
        Some(libc::EINVAL) | Some(libc::ENOSYS) => two_renames(a, b),
        _ => Err(e),
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    two_renames(a, b)
}

/// `b` aside to `a.old`, `a` to `b`, `a.old` to `a`: not atomic, but never loses either.
fn two_renames(a: &Path, b: &Path) -> std::io::Result<()> {
    let mut aside = a.as_os_str().to_owned();
    aside.push(".old");
    let aside = PathBuf::from(aside);
    std::fs::rename(b, &aside)?;
    if let Err(e) = std::fs::rename(a, b) {
        let _ = std::fs::rename(&aside, b);
        return Err(e);
    }
    std::fs::rename(&aside, a)
}

/// Remove temporary folders of fits that died: their lock file is free and old.
pub fn remove_stale(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(stem) = name
            .strip_prefix(TEMP_PREFIX)
            .and_then(|r| r.strip_suffix(".lock"))
        else {
            continue;
        };
        let lock_file = e.path();
        let old = e
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| SystemTime::now().duration_since(t).ok())
            .is_some_and(|age| age > STALE_AFTER);
        if !old {
            continue;
        }
        let Ok(f) = File::options().write(true).open(&lock_file) else {
            continue;
        };
        if f.try_lock().is_ok() {
            let tmp = dir.join(format!("{TEMP_PREFIX}{stem}"));
            for t in [tmp.clone(), PathBuf::from(format!("{}.old", tmp.display()))] {
                if t.is_dir() {
                    let _ = std::fs::remove_dir_all(&t);
                }
            }
            let _ = std::fs::remove_file(&lock_file);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fill_with(text: &'static str) -> impl FnOnce(&Path) -> Result<()> {
        move |d: &Path| {
            for f in FIT.files {
                std::fs::write(d.join(f), text)?;
            }
            Ok(())
        }
    }

    #[test]
    fn earlier_results_are_replaced_and_foreign_files_refused() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a.fit");
        write(&out, &FIT, fill_with("one")).unwrap();
        write(&out, &FIT, fill_with("two")).unwrap();
        assert_eq!(
            std::fs::read_to_string(out.join("report.json")).unwrap(),
            "two"
        );
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let e = write(&out, &FIT, fill_with("three"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("did not write"), "{e}");
        assert_eq!(
            std::fs::read_to_string(out.join("notes.txt")).unwrap(),
            "mine"
        );
        assert_eq!(
            std::fs::read_to_string(out.join("report.json")).unwrap(),
            "two"
        );
        // Nothing temporary is left.
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        assert_eq!(names, vec!["a.fit".to_string()]);
    }

    #[test]
    fn sub_folders_are_checked_too() {
        const KIND: Contents = Contents {
            what: "export",
            files: &["a.txt", "sub/b.txt"],
            dirs: &["sub"],
        };
        let fill = |d: &Path| -> Result<()> {
            std::fs::create_dir(d.join("sub"))?;
            std::fs::write(d.join("a.txt"), "a")?;
            std::fs::write(d.join("sub/b.txt"), "b")?;
            Ok(())
        };
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("x");
        write(&out, &KIND, fill).unwrap();
        write(&out, &KIND, fill).unwrap();
        std::fs::write(out.join("sub/mine.txt"), "mine").unwrap();
        assert!(write(&out, &KIND, fill).is_err());
        assert!(out.join("sub/mine.txt").exists());
    }

    #[test]
    fn a_failed_write_leaves_the_earlier_results() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a.fit");
        write(&out, &FIT, fill_with("one")).unwrap();
        assert!(write(&out, &FIT, |_| bail!("render failed")).is_err());
        assert_eq!(
            std::fs::read_to_string(out.join("report.json")).unwrap(),
            "one"
        );
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_live_lock_is_kept_and_a_free_one_removed() {
        let dir = tempfile::tempdir().unwrap();
        let tmp = dir.path().join(format!("{TEMP_PREFIX}1-x"));
        std::fs::create_dir(&tmp).unwrap();
        let lock = File::create(lock_path(&tmp)).unwrap();
        let old = SystemTime::now() - Duration::from_secs(60);
        lock.set_modified(old).unwrap();
        lock.lock().unwrap();
        remove_stale(dir.path());
        assert!(tmp.exists(), "a live fit's folder was removed");
        drop(lock);
        remove_stale(dir.path());
        assert!(!tmp.exists() && !lock_path(&tmp).exists());
    }
}

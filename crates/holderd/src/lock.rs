//! One controller: holderd holds an exclusive lock on its iceoryx2 instance and on its log's
//! name in its log folder for as long as it runs, so a second holderd on either is refused
//! with the first one named, instead of commanding the same robot or truncating the same log.
//!
//! The locks are the kernel's advisory file locks (`flock`, through `File::try_lock`): a
//! holderd that dies, even by SIGKILL, releases them with its last file descriptor, so no
//! stale lock ever has to be removed by hand. The file holds the holder's process id, which
//! the refusal reads back to name it (with its command line, where `/proc` shows it).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// An exclusive lock held until dropped.
#[derive(Debug)]
pub struct Exclusive {
    _file: File,
    path: PathBuf,
}

impl Exclusive {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The lock file of an iceoryx2 instance and service prefix: in the instance's root folder, or
/// for the system-wide instance in the temporary folder.
pub fn instance_lock_path(root: Option<&Path>, prefix: &str) -> PathBuf {
    let name = format!("holderd-{prefix}.lock");
    match root {
        Some(root) => root.join(name),
        None => std::env::temp_dir().join(name),
    }
}

/// The lock file of the log named `name` (its files `name*.mcap`) in the folder `dir`.
pub fn log_lock_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!(".{name}.lock"))
}

/// Takes the exclusive lock `path` for `what` (for the refusal: "the iceoryx2 instance ..."),
/// or says which process holds it.
pub fn take(path: &Path, what: &str) -> Result<Exclusive> {
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .with_context(|| format!("cannot open the lock file {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            bail!(
                "another holderd runs on {what}: {} holds {}; stop it first",
                holder_text(text.trim()),
                path.display()
            );
        }
        Err(TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("cannot lock {}", path.display()));
        }
    }
    file.set_len(0)
        .and_then(|()| file.rewind())
        .and_then(|()| writeln!(file, "{}", std::process::id()))
        .with_context(|| format!("cannot write the lock file {}", path.display()))?;
    Ok(Exclusive {
        _file: file,
        path: path.to_path_buf(),
    })
}

/// The process named by a lock file's text: "process 1234 (holderd --config x.toml)".
pub fn holder_text(pid: &str) -> String {
    match pid.parse::<u32>() {
        Ok(pid) => match process_command(pid) {
            Some(cmd) => format!("process {pid} ({cmd})"),
            None => format!("process {pid}"),
        },
        Err(_) => "a process".to_string(),
    }
}

/// A process's command line, where `/proc` shows it.
pub fn process_command(pid: u32) -> Option<String> {
    let raw = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let words: Vec<String> = raw
        .split(|&b| b == 0)
        .filter(|w| !w.is_empty())
        .map(|w| String::from_utf8_lossy(w).into_owned())
        .collect();
    (!words.is_empty()).then(|| words.join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_taker_is_refused_with_the_first_named_and_a_released_lock_is_free() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.lock");
        let first = take(&path, "the test").unwrap();
        let text = std::fs::read_to_string(first.path()).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        // A second open file description on the same file: what another process would have.
        let err = take(&path, "the test").unwrap_err().to_string();
        assert!(
            err.contains(&format!("process {}", std::process::id())) && err.contains("the test"),
            "{err}"
        );
        drop(first);
        let again = take(&path, "the test").unwrap();
        drop(again);
    }
}

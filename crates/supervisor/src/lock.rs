//! One supervisor per graph: `teleimp up` holds an exclusive flock(2) on a file named after
//! the graph's prefix, next to the iceoryx2 domain it guards (its root directory,
//! /tmp/iceoryx2 by default), for as long as it runs. A second `up` on the prefix, also
//! one started at the same instant, fails to take it and starts nothing. The kernel drops
//! the lock when the supervisor ends, however it ends (kill -9 included); the file is
//! opened close-on-exec, so the graph's processes never hold it.
//!
//! The file holds the supervisor's pid, for the refusal message only: the lock, not the
//! file's existence, says whether a supervisor runs. The supervisor removes the file when
//! it stops (still holding the lock); one that took the lock of a file removed meanwhile
//! (its path no longer names the locked inode) opens the path again, so two supervisors
//! never hold locks on two files of one path.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use teleimp_runtime::iceoryx_config;

use crate::error::Error;

/// The held lock of one graph; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct GraphLock {
    _file: File,
    pub path: PathBuf,
}

/// Where the lock of graph `prefix` lives: the iceoryx2 root directory of its domain.
pub fn path(prefix: &str) -> Result<PathBuf, Error> {
    let config = iceoryx_config(prefix)?;
    let root = PathBuf::from(config.global.root_path().to_string());
    let graph = if prefix.is_empty() { "default" } else { prefix };
    // The two sites of one graph on one host are two domains, each with its supervisor.
    let site = std::env::var(ipc_types::services::SITE_ENV).unwrap_or_default();
    let name = if site.is_empty() {
        format!("teleimp_{graph}.supervisor.lock")
    } else {
        format!("teleimp_{graph}.{site}.supervisor.lock")
    };
    Ok(root.join(name))
}

/// Who holds the lock of graph `prefix`: `Some(pid)` while a supervisor runs (pid 0 if it
/// has not written it yet), `None` when nobody does. It probes with a shared lock, held
/// for the moment of the call.
pub fn holder(prefix: &str) -> Result<Option<u32>, Error> {
    let path = path(prefix)?;
    let Ok(mut file) = File::open(&path) else {
        return Ok(None);
    };
    // SAFETY: flock on a descriptor this function owns; no memory is involved.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) } == 0 {
        return Ok(None);
    }
    Ok(Some(read_pid(&mut file)))
}

/// Takes the lock of graph `prefix`, or says which supervisor holds it.
pub fn acquire(prefix: &str) -> Result<GraphLock, Error> {
    let path = path(prefix)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    let give_up = Instant::now() + Duration::from_millis(500);
    loop {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o644)
            .open(&path)
            .map_err(|e| format!("cannot open the graph lock {}: {e}", path.display()))?;
        // SAFETY: as in `holder`.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(format!("cannot lock {}: {e}", path.display()).into());
            }
            // A supervisor that runs has written its pid. Without one, the lock is held
            // for a moment only: by a supervisor that is starting, or by `holder`'s probe
            // (`teleimp status`, `down --force`), which must not make a start fail.
            let pid = read_pid(&mut file);
            if (pid != 0 && crate::alive(pid as u64)) || Instant::now() > give_up {
                return Err(refusal(prefix, &path, pid).into());
            }
            std::thread::sleep(Duration::from_millis(10));
            continue;
        }
        let locked = file.metadata()?.ino();
        match std::fs::metadata(&path) {
            Ok(m) if m.ino() == locked => {}
            // The holder before removed the file between our open and our lock.
            _ => continue,
        }
        file.set_len(0)?;
        file.rewind()?;
        writeln!(file, "{}", std::process::id())?;
        return Ok(GraphLock { _file: file, path });
    }
}

impl Drop for GraphLock {
    /// Removed while still locked: a supervisor waiting on this file sees it gone and
    /// opens the path again.
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn refusal(prefix: &str, path: &std::path::Path, pid: u32) -> String {
    let who = if pid == 0 {
        "another supervisor (starting)".to_string()
    } else {
        format!("the supervisor pid {pid}")
    };
    format!(
        "graph '{prefix}' is already run by {who} (lock {}); nothing was started: stop it \
         with `teleimp --prefix {prefix} down`, or choose another --prefix",
        path.display()
    )
}

fn read_pid(file: &mut File) -> u32 {
    let mut s = String::new();
    let _ = file.read_to_string(&mut s);
    s.trim().parse().unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_of_one_prefix_is_refused_and_names_the_holder() {
        let prefix = format!("locktest{}", std::process::id());
        let first = acquire(&prefix).unwrap();
        assert_eq!(holder(&prefix).unwrap(), Some(std::process::id()));
        // flock locks belong to the open file description: a second open in this process
        // conflicts as a second process would.
        let err = acquire(&prefix).unwrap_err().to_string();
        assert!(
            err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        let path = first.path.clone();
        drop(first);
        assert!(!path.exists(), "the lock file outlived its lock");
        assert_eq!(holder(&prefix).unwrap(), None);
        let again = acquire(&prefix).unwrap();
        assert_eq!(holder(&prefix).unwrap(), Some(std::process::id()));
        drop(again);
    }
}

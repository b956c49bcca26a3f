//! The supervisor's children as operating-system processes: SIGCHLD as a file descriptor
//! that wakes the WaitSet, how a child is started (own process group, PR_SET_PDEATHSIG) and
//! stopped (SIGTERM, then SIGKILL), how its end is described, and what became of its
//! SCHED_FIFO request.

use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};

use crate::error::Error;

/// SIGCHLD as a readable file descriptor (signalfd), so a child's exit wakes the WaitSet.
/// SIGCHLD must be blocked in every thread: [`block_sigchld`] before any thread starts.
pub struct ChildSignals {
    fd: FileDescriptor,
}

impl std::fmt::Debug for ChildSignals {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ChildSignals")
    }
}

fn sigchld_set() -> libc::sigset_t {
    // SAFETY: sigset_t is plain data; sigemptyset/sigaddset only write into it.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGCHLD);
        set
    }
}

impl ChildSignals {
    pub fn new() -> Result<Self, Error> {
        let set = sigchld_set();
        // SAFETY: a signal set we own; the new descriptor is owned by FileDescriptor.
        let raw = unsafe { libc::signalfd(-1, &set, libc::SFD_NONBLOCK | libc::SFD_CLOEXEC) };
        let fd = FileDescriptor::new(raw).ok_or_else(|| {
            format!(
                "cannot create a signalfd for SIGCHLD: {}",
                std::io::Error::last_os_error()
            )
        })?;
        Ok(Self { fd })
    }

    /// Consumes the pending SIGCHLDs (the children themselves are reaped by pid).
    pub fn drain(&self) {
        let mut buf = [0u8; 128 * 8];
        // SAFETY: reading into a buffer we own from our non-blocking descriptor.
        while unsafe { libc::read(self.fd.native_handle(), buf.as_mut_ptr().cast(), buf.len()) } > 0
        {
        }
    }
}

impl FileDescriptorBased for ChildSignals {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for ChildSignals {}

/// Blocks SIGCHLD in the calling thread and every thread it starts later.
pub fn block_sigchld() -> Result<(), Error> {
    let set = sigchld_set();
    // SAFETY: changes this thread's signal mask only.
    let rc = unsafe { libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) };
    if rc != 0 {
        return Err(format!("cannot block SIGCHLD: error {rc}").into());
    }
    Ok(())
}

/// Makes `cmd` start its process in a process group of its own (a Ctrl-C in the terminal
/// reaches only the supervisor) and with PR_SET_PDEATHSIG (it does not outlive a killed
/// supervisor).
pub fn own_group_and_parent_death(cmd: &mut Command) {
    // SAFETY: only async-signal-safe calls between fork and exec. (std resets the signal
    // mask of the child, so the blocked SIGCHLD is not inherited.)
    unsafe {
        cmd.pre_exec(|| {
            libc::setpgid(0, 0);
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
}

/// SIGKILL to a child not reaped yet (it works on a stopped one too).
pub fn kill(pid: u64) {
    // SAFETY: signalling our own child, which we have not reaped yet.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
}

/// SIGTERM, waiting up to `timeout` (reaping), then SIGKILL. Returns how it ended. A child
/// already reaped is not signalled (its pid may be another process's by now).
pub fn terminate(child: &mut Child, timeout: Duration) -> String {
    if let Ok(Some(s)) = child.try_wait() {
        return describe(&s);
    }
    let t0 = Instant::now();
    // SAFETY: signalling our own child, which we have not reaped yet.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break Some(s),
            Ok(None) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(2)),
            _ => break None,
        }
    };
    match status {
        Some(s) => describe(&s),
        None => {
            let _ = child.kill();
            match child.wait() {
                Ok(s) => format!("{} (after SIGKILL)", describe(&s)),
                Err(e) => format!("cannot be reaped: {e}"),
            }
        }
    }
}

/// "exit 0", "exit 1", "killed by signal 9".
pub fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(0), _) => "exit 0".into(),
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "ended".into(),
    }
}

/// True while `pid` exists and is not a zombie.
pub fn alive(pid: u64) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .map(|(_, rest)| !rest.trim_start().starts_with('Z'))
            .unwrap_or(false),
        Err(_) => false,
    }
}

/// What became of the SCHED_FIFO priority `want` that process `pid` was asked to apply:
/// applied, or refused (the process runs at SCHED_OTHER; its log says why).
pub fn scheduling_note(pid: u64, want: i32) -> String {
    // SAFETY: plain syscalls on a child process, reading into a struct we own.
    let (policy, prio) = unsafe {
        let mut p = libc::sched_param { sched_priority: 0 };
        let policy = libc::sched_getscheduler(pid as libc::pid_t);
        libc::sched_getparam(pid as libc::pid_t, &mut p);
        (policy, p.sched_priority)
    };
    if policy == libc::SCHED_FIFO && prio == want {
        format!("SCHED_FIFO priority {want}")
    } else {
        format!("SCHED_FIFO priority {want} refused: runs at SCHED_OTHER (its log says why)")
    }
}

//! Optional real-time settings. None is required to run: each is applied when the process
//! is permitted to, and a refusal is reported, not fatal.

/// What to apply; the default applies nothing.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Settings {
    /// SCHED_FIFO priority 1..=99.
    pub priority: Option<i32>,
    /// CPUs to pin the process to.
    pub cpus: Vec<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub mlockall: bool,
}

/// The outcome of one setting, for the process's start-up report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Applied(String),
    Refused(String),
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::Applied(s) => write!(f, "applied: {s}"),
            Outcome::Refused(s) => write!(f, "refused: {s}"),
        }
    }
}

fn errno() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Applies the settings to the calling process and says what happened to each.
pub fn apply(settings: &Settings) -> Vec<Outcome> {
    let mut out = Vec::new();
    if let Some(priority) = settings.priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: plain syscall with a parameter struct we own; pid 0 is this process.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        out.push(if rc == 0 {
            Outcome::Applied(format!("SCHED_FIFO priority {priority}"))
        } else {
            Outcome::Refused(format!("SCHED_FIFO priority {priority}: {}", errno()))
        });
    }
    if !settings.cpus.is_empty() {
        // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET only touch it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            for &cpu in &settings.cpus {
                libc::CPU_SET(cpu, &mut set);
            }
            libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        out.push(if rc == 0 {
            Outcome::Applied(format!("CPU affinity {:?}", settings.cpus))
        } else {
            Outcome::Refused(format!("CPU affinity {:?}: {}", settings.cpus, errno()))
        });
    }
    if settings.mlockall {
        // SAFETY: plain syscall.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        out.push(if rc == 0 {
            Outcome::Applied("mlockall".into())
        } else {
            Outcome::Refused(format!("mlockall: {}", errno()))
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_asked_nothing_done() {
        assert!(apply(&Settings::default()).is_empty());
    }

    #[test]
    fn a_refusal_is_reported_not_fatal() {
        // CPU 1023 does not exist on any machine we run on: the kernel refuses it.
        let out = apply(&Settings {
            cpus: vec![1023],
            ..Default::default()
        });
        assert_eq!(out.len(), 1);
        assert!(
            matches!(&out[0], Outcome::Refused(s) if s.contains("1023")),
            "{out:?}"
        );
    }
}

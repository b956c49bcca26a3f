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
    /// A PM QoS request on /dev/cpu_dma_latency: no CPU enters an idle state whose
    /// wake-up takes longer than this many microseconds, for as long as the process runs.
    pub cpu_dma_latency_us: Option<u32>,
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
    if let Some(us) = settings.cpu_dma_latency_us {
        out.push(match hold_cpu_dma_latency(us) {
            Ok(()) => Outcome::Applied(format!(
                "CPU wake-up latency at most {us} us (/dev/cpu_dma_latency, held while the \
                 process runs)"
            )),
            Err(e) => Outcome::Refused(format!("/dev/cpu_dma_latency {us} us: {e}")),
        });
    }
    out
}

/// The open PM QoS request. The kernel keeps a request only while its file is open and
/// drops it when the process ends, however it ends: it is held here, never closed.
static CPU_DMA_LATENCY: std::sync::OnceLock<std::fs::File> = std::sync::OnceLock::new();

/// Why: a CPU that halts when idle (a VM's vCPU exits to the host) comes back slowly and
/// with cold caches; on the project's VM this doubled the solvers' step and the loop's
/// answer time (README, "Real time"). cyclictest makes the same request by default. The
/// kernel keeps the smallest of all open requests, so several processes may hold one.
fn hold_cpu_dma_latency(us: u32) -> std::io::Result<()> {
    use std::io::Write;
    if CPU_DMA_LATENCY.get().is_some() {
        return Ok(());
    }
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    // The device takes a binary s32 in host byte order.
    f.write_all(&(us.min(i32::MAX as u32) as i32).to_ne_bytes())?;
    let _ = CPU_DMA_LATENCY.set(f);
    Ok(())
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

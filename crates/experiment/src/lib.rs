//! The paper's experiments (section IV), in lock-step and deterministic: the decisions of
//! the live graph (fri-bridge's remote, the two solvers, the soft switch, the reference
//! filter, the stiffness estimator) run in order in one thread against the simulated robot
//! (robot-sim's KUKA controller, dynamics and peg-in-hole contact) over simulated time.
//!
//! - [`scene`]: the CHOICES the paper leaves open, posture A, the self-motion;
//! - [`lockstep`]: one FRI cycle of the graph at a time;
//! - [`paper1`]: experiment 1, min-effort then CMS-CDS after the press (figures 2, 3);
//! - [`paper2`]: experiment 2, a recorded operator replayed through the Cartesian baseline,
//!   CMS-CDS and CMS alone, the SEI of eq. 18 (figures 4, 5);
//! - [`sensitivity`]: the two reductions over start postures, W, payloads and K_h.
//!
//! Not for figures, files or progress bars (the `teleimp experiment` command draws and
//! writes), and not a stand-in for the live processes: their loops, waits and sockets are
//! tested against the real graph.

pub mod lockstep;
pub mod paper1;
pub mod paper2;
pub mod scene;
pub mod sensitivity;

/// Why an experiment could not run or finish.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A choice is unusable: the option, and why.
    Choice { key: String, why: String },
    /// The simulated robot stopped, refused a command or left command mode.
    Robot(String),
    /// A controller or a computation had no solution (a singular Jacobian or matrix).
    Singular(String),
    /// The run did not reach what the experiment measures (no handover, no contact).
    Outcome(String),
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::Choice { key, why } => write!(f, "{key}: {why}"),
            Error::Robot(why) | Error::Singular(why) | Error::Outcome(why) => f.write_str(why),
        }
    }
}

impl std::error::Error for Error {}

pub(crate) fn robot(why: impl Into<String>) -> Error {
    Error::Robot(why.into())
}

pub(crate) fn singular(why: impl Into<String>) -> Error {
    Error::Singular(why.into())
}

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

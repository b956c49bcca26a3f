//! What several processes of the graph share, as nodes on teleimp-runtime's Node trait:
//!
//! - [`solver`]: the node both null-space solvers are (min-effort-solver, cms-cds-solver):
//!   robot/state and sensors/mocap in, the solvers' shell (`teleimp_control::shell`)
//!   around the solver, the target or the idle record out;
//! - [`acquisition`]: the node the acquisition processes are (emg, mocap, ft): one sensor
//!   stream at its rate on the graph's sample clock, from a simulated, device or replayed
//!   source;
//! - [`tap`]: a subscriber of any sample type, drained as bytes (recorder, viz,
//!   site-link).
//!
//! Not for algorithms (crates/control, crates/dsp) nor for one process's own I/O (its
//! directory in processes/).

pub mod acquisition;
pub mod solver;
pub mod tap;

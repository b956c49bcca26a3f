//! Joint limits of the KUKA LWR 4+ (ROBOT.md). Part of the contract between processes: the
//! robot (robot-sim) stops on a command outside them, so the bridge keeps every command inside.
//! The robot model (URDF) carries the same numbers for the algorithms.

const DEG: f64 = core::f64::consts::PI / 180.0;

/// Position limits, rad (symmetric).
pub const POSITION: [f64; 7] = [
    170.0 * DEG,
    120.0 * DEG,
    170.0 * DEG,
    120.0 * DEG,
    170.0 * DEG,
    120.0 * DEG,
    170.0 * DEG,
];

/// Velocity limits, rad/s.
pub const VELOCITY: [f64; 7] = [
    110.0 * DEG,
    110.0 * DEG,
    128.0 * DEG,
    128.0 * DEG,
    204.0 * DEG,
    184.0 * DEG,
    184.0 * DEG,
];

/// True if `q` is finite and within joint `i`'s position limits.
pub fn within_position(i: usize, q: f64) -> bool {
    q.is_finite() && q.abs() <= POSITION[i]
}

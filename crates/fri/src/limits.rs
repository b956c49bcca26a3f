//! Limits of the KUKA LWR 4+ (ROBOT.md) and the ranges its FRI commands accept: the one
//! source of these numbers. The robot (robot-sim) stops on a command outside them, so the
//! remote keeps every command inside. The robot model's URDF carries the same joint limits
//! for the algorithms (checked by teleimp-robot-model's tests).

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

/// Highest joint stiffness the controller accepts, Nm/rad (the configuration's
/// `JointStiffness` is checked against the same number).
pub const JOINT_STIFFNESS: f64 = teleimp_config::JointStiffness::MAX;
/// Highest Cartesian stiffness accepted: translational N/m, rotational Nm/rad.
pub const CART_STIFFNESS_LIN: f64 = 5000.0;
pub const CART_STIFFNESS_ROT: f64 = 300.0;
/// Damping is a ratio (FRI's normalised damping) within 0..=DAMPING.
pub const DAMPING: f64 = 1.0;
/// Cartesian set-point speed limits, m/s and rad/s.
pub const CART_SPEED: f64 = 1.0;
pub const CART_ANGULAR_SPEED: f64 = 2.0;
/// Additional wrench limits (Cartesian impedance), N and Nm.
pub const ADD_FORCE: f64 = 150.0;
pub const ADD_TORQUE: f64 = 20.0;

//! The rigid-body model of a serial-chain robot (the KUKA LWR 4+ in teleimp), loaded from
//! URDF, and the textbook algorithms the controllers and the simulator need.
//!
//! Data and model are kept apart, as in Pinocchio: a [`Model`] holds what the URDF says
//! (placements, axes, inertias, limits, payload); a [`Data`] holds what one configuration
//! gives (world frames, axes, centres of mass), filled by [`forward_kinematics`]. Every
//! other algorithm reads both and allocates nothing: fixed-size nalgebra types only.
//!
//! - kinematics: [`forward_kinematics`], [`frame_pose`], [`jacobian`], [`frame_jacobian`],
//!   [`com_jacobian`], [`jacobian_derivatives`] (dJ/dq_i);
//! - dynamics: [`gravity_torque`] (tau_g, eq. 4), [`gravity_derivative`] (H = d tau_g/dq),
//!   [`crba`] (mass matrix), [`rnea`] and [`bias_forces`];
//! - [`weighted_pseudo_inverse`] (J# = W^-1 J^T (J W^-1 J^T)^-1).
//!
//! Conventions: everything in the base (world) frame; a Jacobian's rows are
//! (vx vy vz wx wy wz) with the linear part taken at the given point; the generalized
//! gravity tau_g is the torque that holds the robot still against gravity
//! (M qdd + c + tau_g = tau).
//!
//! It is not for control laws or simulation (crates control and sim), nor for URDF features
//! beyond serial chains of revolute and fixed joints.

mod algorithms;
mod model;
mod urdf;

pub use algorithms::*;
pub use model::{Body, Data, FrameId, Joint, Model, Payload, PayloadConfig, PayloadError};
pub use urdf::{UrdfError, URDF_CAP};

/// The LWR 4+: 7 revolute joints.
pub const LWR_DOF: usize = 7;
pub type LwrModel = Model<LWR_DOF>;
pub type LwrData = Data<LWR_DOF>;

/// The shipped URDF of the LWR 4+ (configs/robot/kuka_lwr4plus.urdf).
pub const LWR_URDF: &str = include_str!("../../../configs/robot/kuka_lwr4plus.urdf");

/// The shipped LWR 4+ model with the default payload (1.0 kg at 0.06 m along flange z).
pub fn lwr4plus() -> LwrModel {
    lwr4plus_with(Payload::default_lwr())
}

/// The shipped LWR 4+ model with `payload`.
pub fn lwr4plus_with(payload: Payload) -> LwrModel {
    let mut m = LwrModel::from_urdf_str(LWR_URDF, None).expect("the shipped URDF is valid");
    m.set_payload(payload);
    m
}

//! The controllers of the paper, as pure functions over the robot model:
//!
//! - [`min_effort`]: the minimum-effort null-space controller (eq. 3-5);
//! - [`cms_cds`]: the common-mode and configuration-dependent stiffness controller
//!   (eq. 6-15) and its CMS-only variant;
//! - [`switch`]: the priority-based soft switch between them (eq. 16-17);
//! - [`per_joint`]: beyond the paper, K_c = diag(k_1..k_7) fitted to K_h every step, the
//!   null space descending the fitted error (eq. P1-P3 of docs/PER_JOINT.md);
//! - [`baseline`]: the original Tele-Impedance Cartesian stiffness law;
//! - [`stiffness`]: vect(), the stiffness error norm and the SEI (eq. 18);
//! - [`reference`]: the operator's wrist pose mapped to the desired flange pose, held
//!   while the operator's site is silent;
//! - [`hold`]: the K_h tracked when estimates may stop: the safe stiffness, blended;
//! - [`shell`]: what both solvers do around their step at every robot state (engage,
//!   anchor, hold, brake, limits), the same in the processes, the experiments and rerun;
//! - [`solvers`]: the two solvers as the shell drives them, with their other inputs;
//! - [`limits`]: the share of a null-space step that keeps every joint inside its limits;
//! - [`task`]: both solvers for a task of fewer DoF (the peg's axis free: 2 DoF of
//!   redundancy), beyond the paper;
//! - [`solver_config`]: the solvers' configuration files, validated.
//!
//! Variables are named after the paper (k_cms, K_s, J_y, xi); each equation is cited where
//! it is implemented, with the FIX and CHOICE readings of the design's EQUATIONS.md.
//! Not for I/O, timing or processes: the solver processes and the experiments call these.

pub mod baseline;
pub mod cms_cds;
pub mod hold;
pub mod limits;
pub mod min_effort;
pub mod per_joint;
pub mod reference;
pub mod shell;
pub mod solver_config;
pub mod solvers;
pub mod stiffness;
pub mod switch;
pub mod task;

pub type V7 = nalgebra::SVector<f64, 7>;

/// Where a step starts, for every step function: the model and its data, the joints q,
/// the flange pose x_d to reach, the period dt.
pub struct At<'a> {
    pub model: &'a teleimp_robot_model::LwrModel,
    pub data: &'a mut teleimp_robot_model::LwrData,
    pub q: &'a V7,
    pub x_d: &'a nalgebra::Isometry3<f64>,
    pub dt: f64,
}

impl<'a> At<'a> {
    /// In the order of the fields: model, data, q, x_d, dt.
    pub fn new(
        model: &'a teleimp_robot_model::LwrModel,
        data: &'a mut teleimp_robot_model::LwrData,
        q: &'a V7,
        x_d: &'a nalgebra::Isometry3<f64>,
        dt: f64,
    ) -> Self {
        Self {
            model,
            data,
            q,
            x_d,
            dt,
        }
    }

    /// Forward kinematics at q (into data): the flange's Jacobian and pose.
    pub fn flange(&mut self) -> (teleimp_robot_model::Jacobian<7>, nalgebra::Isometry3<f64>) {
        use teleimp_robot_model::{forward_kinematics, frame_jacobian, frame_pose};
        forward_kinematics(self.model, self.data, self.q);
        let tip = self.model.tip;
        (
            frame_jacobian(self.model, self.data, tip),
            frame_pose(self.model, self.data, tip),
        )
    }
}

pub type M7 = nalgebra::SMatrix<f64, 7, 7>;
pub type M6 = nalgebra::Matrix6<f64>;

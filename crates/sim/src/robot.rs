//! The LWR 4+ under KUKA's control laws, integrated with RK4.

use nalgebra::{Isometry3, Matrix6, SMatrix, SVector, Vector6};
use teleimp_robot_model::{
    bias_forces, crba, forward_kinematics, frame_jacobian, frame_pose, gravity_torque, pose_error,
    Jacobian, LwrData, LwrModel,
};

type V7 = SVector<f64, 7>;

/// What the robot's controller does, with its set-points. Held constant over a step; the
/// law itself is evaluated at every integrator stage, like the robot's fast inner loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Motors off: no torque at all, not even gravity compensation (for testing the
    /// dynamics).
    Off,
    /// Joint position servo: tau = M (w^2 (q_d - q) - 2 w qd) + tau_g, every joint a
    /// critically damped second-order system at `Gains::position_bandwidth_hz`, decoupled
    /// (KUKA's position controller is not public; this is a documented stand-in).
    Position { q_d: V7 },
    /// tau = k_j (q_d - q) - D qd + tau_add + tau_g, with D_i = 2 zeta_i sqrt(k_i M_ii).
    JointImpedance {
        q_d: V7,
        /// Nm/rad.
        stiffness: V7,
        /// Damping ratios zeta (FRI's normalised jntDamping).
        damping: V7,
        tau_add: V7,
    },
    /// tau = J^T (K_c e(x_d, x) + F_add) - J^T D_c J qd - d_null N qd + tau_g with
    /// D_c,i = 2 zeta_i sqrt(K_c,i Lambda_ii), e = (position error, rotation vector of
    /// R_d R^T), N the null-space projector of J.
    CartesianImpedance {
        x_d: Isometry3<f64>,
        /// N/m (x y z), Nm/rad (rx ry rz).
        stiffness: Vector6<f64>,
        /// Damping ratios zeta.
        damping: Vector6<f64>,
        /// Additional wrench at the flange, base frame (fx fy fz tx ty tz).
        f_add: Vector6<f64>,
    },
}

/// Fixed properties of the simulated controller and mechanics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Bandwidth of the position servo, Hz.
    pub position_bandwidth_hz: f64,
    /// Joint damping in the null space of Cartesian impedance, Nm s/rad.
    pub null_space_damping: f64,
    /// Stiffness and damping of the joint-limit stops, Nm/rad and Nm s/rad.
    pub stop_stiffness: f64,
    pub stop_damping: f64,
    /// Viscous joint friction, Nm s/rad (0: none).
    pub viscous_friction: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Self {
            position_bandwidth_hz: 20.0,
            null_space_damping: 1.0,
            stop_stiffness: 5000.0,
            stop_damping: 50.0,
            viscous_friction: 0.0,
        }
    }
}

/// Integration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// RK4 substeps per call of [`RobotSim::step`]: 4 at a 1 ms step is a 4 kHz integrator,
    /// enough for the stiffest mode of the LWR (joint 7, whose inertia is tiny) under
    /// thousands of Nm/rad; 2 is not (measured: a spurious steady velocity appears).
    pub substeps: u32,
    pub gains: Gains,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            substeps: 4,
            gains: Gains::default(),
        }
    }
}

/// What happened during the last step (at its end).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepReport {
    /// Motor torque (after the torque limits).
    pub tau_motor: V7,
    /// External wrench at the flange, base frame (environment + applied).
    pub f_ext: Vector6<f64>,
    /// J^T f_ext.
    pub tau_ext: V7,
    /// Bit i set: joint i was in its limit stop.
    pub stops: u8,
    /// Bit i set: joint i's motor torque was clipped.
    pub torque_limited: u8,
}

/// The wrench the surroundings apply at the flange (base frame), given the flange pose and
/// twist (v, w in the base frame).
pub trait Environment {
    fn wrench(&self, flange: &Isometry3<f64>, twist: &Vector6<f64>) -> Vector6<f64>;
}

/// Free space.
pub struct Nothing;

impl Environment for Nothing {
    fn wrench(&self, _: &Isometry3<f64>, _: &Vector6<f64>) -> Vector6<f64> {
        Vector6::zeros()
    }
}

pub struct RobotSim {
    pub model: LwrModel,
    pub config: SimConfig,
    pub q: V7,
    pub qd: V7,
    /// Simulated time, s.
    pub t: f64,
    /// A wrench applied at the flange in addition to the environment's (tests, experiments).
    pub applied_wrench: Vector6<f64>,
    data: LwrData,
    report: StepReport,
}

impl RobotSim {
    pub fn new(model: LwrModel, config: SimConfig, q: V7) -> Self {
        let mut s = Self {
            model,
            config,
            q,
            qd: V7::zeros(),
            t: 0.0,
            applied_wrench: Vector6::zeros(),
            data: LwrData::default(),
            report: StepReport::default(),
        };
        forward_kinematics(&s.model, &mut s.data, &q);
        s
    }

    /// Kinematics and dynamics at the current state (for the FRI measurement).
    pub fn data(&self) -> &LwrData {
        &self.data
    }
    pub fn report(&self) -> &StepReport {
        &self.report
    }
    pub fn flange(&self) -> Isometry3<f64> {
        frame_pose(&self.model, &self.data, self.model.tip)
    }
    pub fn jacobian(&self) -> Jacobian<7> {
        frame_jacobian(&self.model, &self.data, self.model.tip)
    }
    pub fn mass_matrix(&self) -> SMatrix<f64, 7, 7> {
        crba(&self.model, &self.data)
    }
    pub fn gravity(&self) -> V7 {
        gravity_torque(&self.model, &self.data)
    }
    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self.qd.dot(&(self.mass_matrix() * self.qd))
    }
    pub fn potential_energy(&self) -> f64 {
        let (m, c) = teleimp_robot_model::center_of_mass(&self.model, &self.data);
        -m * self.model.gravity.dot(&c)
    }

    /// Advances by `dt` under `control` in `env`.
    pub fn step(&mut self, dt: f64, control: &Control, env: &dyn Environment) {
        let n = self.config.substeps.max(1);
        let h = dt / n as f64;
        for _ in 0..n {
            let (q, qd) = (self.q, self.qd);
            let (k1q, k1v, _) = self.derivative(&q, &qd, control, env);
            let (k2q, k2v, _) = self.derivative(
                &(q + k1q * (h / 2.0)),
                &(qd + k1v * (h / 2.0)),
                control,
                env,
            );
            let (k3q, k3v, _) = self.derivative(
                &(q + k2q * (h / 2.0)),
                &(qd + k2v * (h / 2.0)),
                control,
                env,
            );
            let (k4q, k4v, _) = self.derivative(&(q + k3q * h), &(qd + k3v * h), control, env);
            self.q = q + (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
            self.qd = qd + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0);
            self.t += h;
        }
        // Leave data and report describing the final state.
        let (q, qd) = (self.q, self.qd);
        let (_, _, report) = self.derivative(&q, &qd, control, env);
        self.report = report;
    }

    /// (qd, qdd, report) at the state (q, qd); leaves `self.data` at q.
    fn derivative(
        &mut self,
        q: &V7,
        qd: &V7,
        control: &Control,
        env: &dyn Environment,
    ) -> (V7, V7, StepReport) {
        forward_kinematics(&self.model, &mut self.data, q);
        let data = &self.data;
        let model = &self.model;
        let m = crba(model, data);
        let bias = bias_forces(model, data, qd);
        let j = frame_jacobian(model, data, model.tip);
        let flange = frame_pose(model, data, model.tip);
        let g = &self.config.gains;

        let mut tau = match control {
            Control::Off => V7::zeros(),
            Control::Position { q_d } => {
                let w = 2.0 * std::f64::consts::PI * g.position_bandwidth_hz;
                m * (w * w * (q_d - q) - qd * (2.0 * w)) + gravity_torque(model, data)
            }
            Control::JointImpedance {
                q_d,
                stiffness,
                damping,
                tau_add,
            } => {
                V7::from_fn(|i, _| {
                    let d = 2.0 * damping[i] * (stiffness[i] * m[(i, i)]).sqrt();
                    stiffness[i] * (q_d[i] - q[i]) - d * qd[i] + tau_add[i]
                }) + gravity_torque(model, data)
            }
            Control::CartesianImpedance {
                x_d,
                stiffness,
                damping,
                f_add,
            } => {
                let e = pose_error(x_d, &flange);
                // Task-space inertia Lambda = (J M^-1 J^T)^-1 for the damping design.
                let m_inv_jt = m.cholesky().map(|c| c.solve(&j.transpose()));
                let lambda = m_inv_jt
                    .and_then(|x| (j * x).try_inverse())
                    .unwrap_or_else(Matrix6::zeros);
                let xd = j * qd;
                let f = Vector6::from_fn(|i, _| {
                    let d = 2.0 * damping[i] * (stiffness[i] * lambda[(i, i)].max(0.0)).sqrt();
                    stiffness[i] * e[i] - d * xd[i] + f_add[i]
                });
                let null = match teleimp_robot_model::weighted_pseudo_inverse(&j, &V7::repeat(1.0))
                {
                    Some(jp) => {
                        (SMatrix::<f64, 7, 7>::identity() - jp * j) * qd * g.null_space_damping
                    }
                    None => qd * g.null_space_damping,
                };
                j.transpose() * f - null + gravity_torque(model, data)
            }
        };
        let mut torque_limited = 0u8;
        for i in 0..7 {
            let limit = model.joints[i].effort;
            if tau[i].abs() > limit {
                tau[i] = tau[i].clamp(-limit, limit);
                torque_limited |= 1 << i;
            }
        }
        let mut stops = 0u8;
        let mut tau_stop = V7::zeros();
        for i in 0..7 {
            let (lo, hi) = (model.joints[i].lower, model.joints[i].upper);
            let over = if q[i] > hi {
                q[i] - hi
            } else if q[i] < lo {
                q[i] - lo
            } else {
                0.0
            };
            if over != 0.0 {
                stops |= 1 << i;
                tau_stop[i] = -g.stop_stiffness * over - g.stop_damping * qd[i];
            }
        }
        let f_ext = env.wrench(&flange, &(j * qd)) + self.applied_wrench;
        let tau_ext = j.transpose() * f_ext;
        let rhs = tau + tau_stop + tau_ext - bias - qd * g.viscous_friction;
        let qdd = m
            .cholesky()
            .map(|c| c.solve(&rhs))
            .unwrap_or_else(V7::zeros);
        (
            *qd,
            qdd,
            StepReport {
                tau_motor: tau,
                f_ext,
                tau_ext,
                stops,
                torque_limited,
            },
        )
    }
}

/// A constant wrench, for tests.
pub struct Constant(pub Vector6<f64>);

impl Environment for Constant {
    fn wrench(&self, _: &Isometry3<f64>, _: &Vector6<f64>) -> Vector6<f64> {
        self.0
    }
}

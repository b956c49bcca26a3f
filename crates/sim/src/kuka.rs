//! The KUKA controller side of FRI around the simulated robot: what the robot does with a
//! command datagram in each control mode, how it holds in monitor mode, and what it puts
//! into the measurement. The protocol session (timing, quality, monitor/command) is
//! teleimp_fri::robot; this adds the robot.
//!
//! Control-mode changes are asked for over FRI's KRL exchange block, as a KRL program
//! would read them: the remote writes the FRI control mode code (1 position, 2 Cartesian
//! impedance, 3 joint impedance) into intData[0]. The change happens only in monitor mode;
//! in command mode it is refused and counted. The measurement echoes the active mode in
//! intData[0] and the refusals so far in intData[1].
//!
//! The controller's cycle is [`CycleClock`] (when measurements are due, its own overruns)
//! and [`Kuka::end_cycle`], which reports what each cycle changed ([`CycleEnd`]) and adds
//! it up ([`CycleTotals`]).

use nalgebra::{
    Isometry3, Matrix3, Rotation3, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};
use serde::Deserialize;
use teleimp_config::{Invalid, Validate};
use teleimp_fri::robot::{
    required_flags, Answer, ModeRequest, QualityThresholds, RobotSession, Transition,
};
use teleimp_fri::{flags, Command, ControlMode, Measurement, Quality, State};

use crate::robot::{Control, Environment, RobotSim};

type V7 = SVector<f64, 7>;

/// What the KRL program sets while FRI is not commanding: the gains the robot holds with
/// in monitor mode, per control mode (robot-sim's `[krl]` table). Damping values are ratios
/// (FRI's normalised damping).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KrlDefaults {
    /// Nm/rad.
    pub joint_stiffness: [f64; 7],
    pub joint_damping: [f64; 7],
    /// N/m (x, y, z), Nm/rad (about x, y, z).
    pub cart_stiffness: [f64; 6],
    pub cart_damping: [f64; 6],
}

impl Default for KrlDefaults {
    fn default() -> Self {
        Self {
            joint_stiffness: [1000.0; 7],
            joint_damping: [0.7; 7],
            cart_stiffness: [2000.0, 2000.0, 2000.0, 200.0, 200.0, 200.0],
            cart_damping: [0.7; 6],
        }
    }
}

impl Validate for KrlDefaults {
    fn validate(&self) -> Result<(), Invalid> {
        let stiffness = 0.0..=ranges::JOINT_STIFFNESS;
        if !self.joint_stiffness.iter().all(|v| stiffness.contains(v)) {
            return Err(Invalid::new(
                "joint_stiffness",
                "must be within 0..=5000 Nm/rad",
            ));
        }
        let damping = 0.0..=ranges::DAMPING;
        if !self
            .joint_damping
            .iter()
            .chain(&self.cart_damping)
            .all(|v| damping.contains(v))
        {
            return Err(Invalid::new("", "damping ratios must be within 0..=1"));
        }
        if !self
            .cart_stiffness
            .iter()
            .all(|v| (0.0..=5000.0).contains(v))
        {
            return Err(Invalid::new("cart_stiffness", "must be within 0..=5000"));
        }
        Ok(())
    }
}

/// What closing a cycle did ([`Kuka::end_cycle`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleEnd {
    /// The session's change of state (command mode entered, or left for low quality).
    pub transition: Transition,
    /// The cycle had its answer in time.
    pub answered: bool,
    /// The robot left command mode during the cycle (low quality, a limit stop, a fault).
    pub dropped_to_monitor: bool,
    pub quality_changed: bool,
    /// The simulation became non-finite: its state was reset and the robot stopped.
    pub fault: bool,
}

/// What the closed cycles added up to since start (the session counts the answers).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct CycleTotals {
    pub drops_to_monitor: u64,
    pub quality_changes: u64,
    pub sim_faults: u64,
}

/// The controller's cycle clock, on absolute time: each measurement due one period after
/// the one before. A measurement sent more than a quarter period after it was due is the
/// controller's own overrun (its host stalled; the remote is still judged from the moment
/// it was actually sent). A controller that never stalls keeps its period: after an
/// overrun the clock re-phases, the next measurement due a full period after the late one
/// instead of early (or as a burst of catch-up ones), so the remote never gets a cycle
/// much shorter than the period. Otherwise the clock stays on its ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleClock {
    period_ns: u64,
    due_ns: u64,
    overruns: u64,
}

impl CycleClock {
    /// The first measurement due one period after `start_ns`.
    pub fn new(start_ns: u64, period_ns: u64) -> Self {
        Self {
            period_ns,
            due_ns: start_ns + period_ns,
            overruns: 0,
        }
    }

    /// When the next measurement is due.
    pub fn due_ns(&self) -> u64 {
        self.due_ns
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Overruns so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// The measurement due went out at `send_ns`, the controller having woken for it at
    /// `woke_ns`: true if that was an overrun. Moves on to the next one.
    pub fn sent(&mut self, woke_ns: u64, send_ns: u64) -> bool {
        let overran = woke_ns > self.due_ns + self.period_ns / 4;
        self.overruns += u64::from(overran);
        self.due_ns = if overran {
            send_ns + self.period_ns
        } else {
            self.due_ns + self.period_ns
        };
        overran
    }
}

/// Ranges a command must respect beyond the model's joint limits (shared with the bridge).
use teleimp_fri::limits as ranges;

/// What a datagram did.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    None,
    Applied,
    ModeChanged(ControlMode),
    ModeRefused(ControlMode),
    /// The command broke a rule: the robot stopped and dropped to monitor mode.
    Stopped(String),
    Invalid(teleimp_fri::FriError),
    Late,
}

pub struct Kuka<E: Environment> {
    pub sim: RobotSim,
    pub env: E,
    pub krl: KrlDefaults,
    session: RobotSession,
    /// Where the KRL program holds the robot (cmdJntPos, cmdCartPos).
    q_krl: V7,
    x_krl: Isometry3<f64>,
    /// The FRI set-points on top of it.
    q_fri: V7,
    x_fri: Isometry3<f64>,
    control: Control,
    period_s: f64,
    /// State and quality when the open cycle began.
    opened: (State, Quality),
    totals: CycleTotals,
}

fn frame_3x4(x: &Isometry3<f64>) -> [f32; 12] {
    let m = x.to_homogeneous();
    core::array::from_fn(|i| m[(i / 4, i % 4)] as f32)
}

fn from_3x4(v: &[f32; 12]) -> Option<Isometry3<f64>> {
    let r = Matrix3::from_fn(|i, j| v[i * 4 + j] as f64);
    if (r.transpose() * r - Matrix3::identity()).amax() > 1e-3 || r.determinant() < 0.0 {
        return None;
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Some(Isometry3::from_parts(
        Translation3::new(v[3] as f64, v[7] as f64, v[11] as f64),
        rotation,
    ))
}

impl<E: Environment> Kuka<E> {
    pub fn new(
        sim: RobotSim,
        env: E,
        thresholds: QualityThresholds,
        krl: KrlDefaults,
        period_s: f64,
    ) -> Self {
        let q = sim.q;
        let x = sim.flange();
        let mut k = Self {
            sim,
            env,
            krl,
            session: RobotSession::new(thresholds),
            q_krl: q,
            x_krl: x,
            q_fri: q,
            x_fri: x,
            control: Control::Position { q_d: q },
            period_s,
            opened: (State::Monitor, Quality::Unacceptable),
            totals: CycleTotals::default(),
        };
        k.hold();
        k
    }

    pub fn session(&self) -> &RobotSession {
        &self.session
    }

    /// What the cycles closed so far added up to.
    pub fn totals(&self) -> CycleTotals {
        self.totals
    }

    /// The control law in force now.
    pub fn control(&self) -> &Control {
        &self.control
    }

    /// Holds where the robot is, with the KRL gains of the active mode.
    fn hold(&mut self) {
        self.q_krl = self.sim.q;
        self.x_krl = self.sim.flange();
        self.q_fri = self.q_krl;
        self.x_fri = self.x_krl;
        self.control = match self.session.control_mode() {
            ControlMode::Position | ControlMode::Other => Control::Position { q_d: self.q_krl },
            ControlMode::JntImp => Control::JointImpedance {
                q_d: self.q_krl,
                stiffness: self.krl.joint_stiffness.into(),
                damping: self.krl.joint_damping.into(),
                tau_add: V7::zeros(),
            },
            ControlMode::CartImp => Control::CartesianImpedance {
                x_d: self.x_krl,
                stiffness: self.krl.cart_stiffness.into(),
                damping: self.krl.cart_damping.into(),
                f_add: Vector6::zeros(),
            },
        };
    }

    /// Opens a cycle and fills its measurement.
    pub fn begin_cycle(&mut self, msr: &mut Measurement, timestamp: f64) {
        self.opened = (self.session.state(), self.session.quality());
        msr.header.send_seq = self.session.begin_cycle();
        msr.header.refl_seq = 0;
        msr.timestamp = timestamp as f32;
        msr.state = self.session.state();
        msr.quality = self.session.quality();
        msr.miss_rate = self.session.miss_rate();
        msr.answer_rate = 1.0 - msr.miss_rate;
        msr.miss_counter = self.session.counters().misses as u32;
        msr.control = self.session.control_mode();
        msr.krl.int[0] = self.session.control_mode() as i32;
        msr.krl.int[1] = self.session.mode_refusals() as i32;
        let s = &self.sim;
        let r = s.report();
        let j = s.jacobian();
        let m = s.mass_matrix();
        let g = s.gravity();
        for i in 0..7 {
            msr.msr_jnt_pos[i] = s.q[i] as f32;
            msr.cmd_jnt_pos[i] = self.q_krl[i] as f32;
            msr.cmd_jnt_pos_fri_offset[i] = (self.q_fri[i] - self.q_krl[i]) as f32;
            msr.msr_jnt_trq[i] = r.tau_motor[i] as f32;
            msr.est_ext_jnt_trq[i] = r.tau_ext[i] as f32;
            msr.gravity[i] = g[i] as f32;
        }
        msr.msr_cart_pos = frame_3x4(&s.flange());
        msr.cmd_cart_pos = frame_3x4(&self.x_krl);
        msr.cmd_cart_pos_fri_offset = frame_3x4(&(self.x_krl.inverse() * self.x_fri));
        for (fri_r, &r_) in teleimp_fri::CART_ROWS.iter().enumerate() {
            msr.est_ext_tcp_ft[fri_r] = r.f_ext[r_] as f32;
            for c in 0..7 {
                msr.jacobian[fri_r * 7 + c] = j[(r_, c)] as f32;
            }
        }
        for (i, v) in msr.mass_matrix.iter_mut().enumerate() {
            *v = m[(i / 7, i % 7)] as f32;
        }
    }

    /// Handles a datagram received during the open cycle.
    pub fn on_datagram(&mut self, bytes: &[u8]) -> Event {
        self.on_datagram_at(bytes, true)
    }

    /// Handles a datagram; `in_window`: it arrived before the open cycle's answer window
    /// closed (see [`teleimp_fri::robot::RobotSession::on_datagram_at`]).
    pub fn on_datagram_at(&mut self, bytes: &[u8], in_window: bool) -> Event {
        let cmd = match self.session.on_datagram_at(bytes, in_window) {
            Answer::InTime(cmd) => cmd,
            Answer::Late => return Event::Late,
            Answer::Duplicate => return Event::None,
            Answer::Invalid(e) => return Event::Invalid(e),
        };
        if let Ok(mode) = ControlMode::try_from(cmd.krl.int[0] as u16) {
            if cmd.krl.int[0] != 0 {
                match self.session.request_mode(mode) {
                    ModeRequest::Changed => {
                        self.hold();
                        return Event::ModeChanged(mode);
                    }
                    ModeRequest::RefusedInCommandMode => return Event::ModeRefused(mode),
                    ModeRequest::AlreadyActive => {}
                }
            }
        }
        if self.session.state() != State::Command {
            return Event::None;
        }
        match self.apply(&cmd) {
            Ok(()) => Event::Applied,
            Err(why) => {
                self.session.limit_stop();
                self.hold();
                Event::Stopped(why)
            }
        }
    }

    /// Checks a command against the rules of the active mode and makes it the set-point.
    fn apply(&mut self, cmd: &Command) -> Result<(), String> {
        let mode = self.session.control_mode();
        let need = required_flags(mode);
        if cmd.cmd_flags & need != need {
            return Err(format!(
                "cmdFlags {:#06x} lack {:#06x}, required in {mode:?} mode",
                cmd.cmd_flags,
                need & !cmd.cmd_flags
            ));
        }
        let dt = self.period_s;
        let in_range = |v: f32, hi: f64| (0.0..=hi).contains(&(v as f64));
        match mode {
            ControlMode::Position | ControlMode::Other | ControlMode::JntImp => {
                let q = V7::from(cmd.jnt_pos.map(f64::from));
                for i in 0..7 {
                    let jm = &self.sim.model.joints[i];
                    if q[i] < jm.lower || q[i] > jm.upper {
                        return Err(format!("jntPos[{i}] = {} outside the joint limits", q[i]));
                    }
                    if (q[i] - self.q_fri[i]).abs() > jm.velocity * dt * 1.05 {
                        return Err(format!(
                            "jntPos[{i}] steps faster than the joint's velocity limit"
                        ));
                    }
                }
                self.q_fri = q;
                if mode == ControlMode::JntImp {
                    if let Some(i) =
                        (0..7).find(|&i| !in_range(cmd.jnt_stiffness[i], ranges::JOINT_STIFFNESS))
                    {
                        return Err(format!(
                            "jntStiffness[{i}] = {} outside 0..={}",
                            cmd.jnt_stiffness[i],
                            ranges::JOINT_STIFFNESS
                        ));
                    }
                    if let Some(i) =
                        (0..7).find(|&i| !in_range(cmd.jnt_damping[i], ranges::DAMPING))
                    {
                        return Err(format!(
                            "jntDamping[{i}] = {} outside 0..=1",
                            cmd.jnt_damping[i]
                        ));
                    }
                    let tau_add = if cmd.cmd_flags & flags::JNTTRQ != 0 {
                        V7::from(cmd.add_jnt_trq.map(f64::from))
                    } else {
                        V7::zeros()
                    };
                    if let Some(i) =
                        (0..7).find(|&i| tau_add[i].abs() > self.sim.model.joints[i].effort)
                    {
                        return Err(format!(
                            "addJntTrq[{i}] = {} beyond the torque limit",
                            tau_add[i]
                        ));
                    }
                    self.control = Control::JointImpedance {
                        q_d: q,
                        stiffness: V7::from(cmd.jnt_stiffness.map(f64::from)),
                        damping: V7::from(cmd.jnt_damping.map(f64::from)),
                        tau_add,
                    };
                } else {
                    self.control = Control::Position { q_d: q };
                }
            }
            ControlMode::CartImp => {
                let x = from_3x4(&cmd.cart_pos).ok_or("cartPos is not a rigid transform")?;
                let step = (x.translation.vector - self.x_fri.translation.vector).norm();
                let turn = (x.rotation * self.x_fri.rotation.inverse()).angle();
                if step > ranges::CART_SPEED * dt * 1.05
                    || turn > ranges::CART_ANGULAR_SPEED * dt * 1.05
                {
                    return Err(format!(
                        "cartPos moves {step:.4} m / {turn:.4} rad in one cycle"
                    ));
                }
                let k = cmd.cart_stiffness;
                if let Some(i) = (0..6).find(|&i| {
                    !in_range(
                        k[i],
                        if i < 3 {
                            ranges::CART_STIFFNESS_LIN
                        } else {
                            ranges::CART_STIFFNESS_ROT
                        },
                    )
                }) {
                    return Err(format!("cartStiffness[{i}] = {} out of range", k[i]));
                }
                if let Some(i) = (0..6).find(|&i| !in_range(cmd.cart_damping[i], ranges::DAMPING)) {
                    return Err(format!(
                        "cartDamping[{i}] = {} outside 0..=1",
                        cmd.cart_damping[i]
                    ));
                }
                let f_add = if cmd.cmd_flags & flags::TCPFT != 0 {
                    Vector6::from_fn(|i, _| cmd.add_tcp_ft[teleimp_fri::CART_ROWS[i]] as f64)
                } else {
                    Vector6::zeros()
                };
                if Vector3::new(f_add[0], f_add[1], f_add[2]).norm() > ranges::ADD_FORCE
                    || Vector3::new(f_add[3], f_add[4], f_add[5]).norm() > ranges::ADD_TORQUE
                {
                    return Err("addTcpFT beyond its limits".into());
                }
                self.x_fri = x;
                self.control = Control::CartesianImpedance {
                    x_d: x,
                    stiffness: Vector6::from_fn(|i, _| k[i] as f64),
                    damping: Vector6::from_fn(|i, _| cmd.cart_damping[i] as f64),
                    f_add,
                };
            }
        }
        Ok(())
    }

    /// Closes the cycle (a miss if it went unanswered) and advances the robot by one
    /// period: what changed, added to the totals.
    pub fn end_cycle(&mut self) -> CycleEnd {
        let answered = self.session.answered();
        let transition = self.session.end_cycle();
        // Entering command mode starts from where the robot is; leaving it stops there.
        if transition != Transition::None {
            self.hold();
        }
        let q = self.sim.q;
        self.sim.step(self.period_s, &self.control, &self.env);
        let fault = !(self
            .sim
            .q
            .iter()
            .chain(self.sim.qd.iter())
            .all(|v| v.is_finite()));
        if fault {
            self.sim.q = q;
            self.sim.qd = V7::zeros();
            self.session.limit_stop();
            self.hold();
        }
        let (state, quality) = self.opened;
        let end = CycleEnd {
            transition,
            answered,
            dropped_to_monitor: state == State::Command && self.session.state() != State::Command,
            quality_changed: quality != self.session.quality(),
            fault,
        };
        let t = &mut self.totals;
        t.drops_to_monitor += u64::from(end.dropped_to_monitor);
        t.quality_changes += u64::from(end.quality_changed);
        t.sim_faults += u64::from(fault);
        end
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{Nothing, SimConfig};
    use teleimp_fri::{Header, CMD_SIZE};

    const Q0: [f64; 7] = [0.0, -0.4806, 0.0, 1.4496, 0.0, -1.2113, 0.0];

    fn kuka() -> Kuka<Nothing> {
        let t = QualityThresholds {
            command_after_perfect_cycles: 5,
            ..Default::default()
        };
        let sim = RobotSim::new(
            teleimp_robot_model::lwr4plus(),
            SimConfig::default(),
            V7::from(Q0),
        );
        Kuka::new(sim, Nothing, t, KrlDefaults::default(), 0.001)
    }

    /// One cycle answered by `answer(measurement)`.
    fn cycle(k: &mut Kuka<Nothing>, answer: impl Fn(&Measurement) -> Command) -> Event {
        cycle_end(k, answer).0
    }

    /// One cycle answered by `answer(measurement)`, and how it closed.
    fn cycle_end(
        k: &mut Kuka<Nothing>,
        answer: impl Fn(&Measurement) -> Command,
    ) -> (Event, CycleEnd) {
        let mut m = Measurement::default();
        k.begin_cycle(&mut m, 0.0);
        let mut cmd = answer(&m);
        cmd.header = Header {
            send_seq: m.header.send_seq,
            refl_seq: m.header.send_seq,
        };
        let mut buf = [0u8; CMD_SIZE];
        cmd.encode(&mut buf);
        let e = k.on_datagram(&buf);
        (e, k.end_cycle())
    }

    fn mirror(mode: ControlMode) -> impl Fn(&Measurement) -> Command {
        move |m| {
            let mut c = Command {
                cmd_flags: required_flags(mode),
                ..Default::default()
            };
            for i in 0..7 {
                c.jnt_pos[i] = m.cmd_jnt_pos[i] + m.cmd_jnt_pos_fri_offset[i];
            }
            c.jnt_stiffness = [500.0; 7];
            c.jnt_damping = [0.7; 7];
            c.cart_pos = m.msr_cart_pos;
            c.cart_stiffness = [1000.0, 1000.0, 1000.0, 100.0, 100.0, 100.0];
            c.cart_damping = [0.7; 6];
            c.krl.int[0] = mode as i32;
            c
        }
    }

    #[test]
    fn every_mode_reaches_command_mode_and_holds() {
        for mode in [
            ControlMode::Position,
            ControlMode::JntImp,
            ControlMode::CartImp,
        ] {
            let mut k = kuka();
            for _ in 0..300 {
                cycle(&mut k, mirror(mode));
            }
            assert_eq!(k.session().state(), State::Command, "{mode:?}");
            assert_eq!(k.session().control_mode(), mode);
            assert!((k.sim.q - V7::from(Q0)).amax() < 1e-3, "{mode:?} drifted");
            let expected = match mode {
                ControlMode::JntImp => matches!(k.control(), Control::JointImpedance { .. }),
                ControlMode::CartImp => matches!(k.control(), Control::CartesianImpedance { .. }),
                _ => matches!(k.control(), Control::Position { .. }),
            };
            assert!(expected, "{mode:?}: {:?}", k.control());
        }
    }

    #[test]
    fn a_mode_change_in_command_mode_is_refused() {
        let mut k = kuka();
        for _ in 0..300 {
            cycle(&mut k, mirror(ControlMode::JntImp));
        }
        assert_eq!(k.session().state(), State::Command);
        let e = cycle(&mut k, |m| {
            let mut c = mirror(ControlMode::JntImp)(m);
            c.krl.int[0] = ControlMode::CartImp as i32;
            c
        });
        assert_eq!(e, Event::ModeRefused(ControlMode::CartImp));
        assert_eq!(k.session().control_mode(), ControlMode::JntImp);
        assert_eq!(k.session().state(), State::Command);
        let mut m = Measurement::default();
        k.begin_cycle(&mut m, 0.0);
        assert_eq!(m.krl.int, {
            let mut v = [0; 16];
            v[0] = 3;
            v[1] = 1;
            v
        });
    }

    #[test]
    fn out_of_range_commands_stop_the_robot() {
        type Spoil = fn(&mut Command);
        let bad: [(&str, Spoil); 4] = [
            ("stiffness", |c| c.jnt_stiffness[3] = 6000.0),
            ("damping", |c| c.jnt_damping[0] = -0.1),
            ("jump", |c| c.jnt_pos[1] += 0.1),
            ("flags", |c| c.cmd_flags = flags::JNTPOS),
        ];
        for (what, spoil) in bad {
            let mut k = kuka();
            for _ in 0..300 {
                cycle(&mut k, mirror(ControlMode::JntImp));
            }
            let e = cycle(&mut k, |m| {
                let mut c = mirror(ControlMode::JntImp)(m);
                spoil(&mut c);
                c
            });
            assert!(matches!(e, Event::Stopped(_)), "{what}: {e:?}");
            assert_eq!(k.session().state(), State::Monitor, "{what}");
            assert_eq!(k.session().counters().limit_stops, 1);
        }
    }

    #[test]
    fn measurement_reports_the_model_in_fri_conventions() {
        let mut k = kuka();
        let mut m = Measurement::default();
        k.begin_cycle(&mut m, 0.0);
        let j = k.sim.jacobian();
        assert_eq!(m.jacobian[3 * 7 + 2], j[(5, 2)] as f32); // FRI row RZ = wz
        assert_eq!(m.jacobian[5 * 7 + 2], j[(3, 2)] as f32); // FRI row RX = wx
        assert_eq!(m.gravity[1], k.sim.gravity()[1] as f32);
        let x = from_3x4(&m.msr_cart_pos).unwrap();
        assert!((x.translation.vector - k.sim.flange().translation.vector).norm() < 1e-6);
        assert!(from_3x4(&[2.0; 12]).is_none());
    }

    #[test]
    fn closing_a_cycle_reports_what_changed_and_adds_it_up() {
        let mut k = kuka();
        let ends: Vec<CycleEnd> = (0..300)
            .map(|_| cycle_end(&mut k, mirror(ControlMode::Position)).1)
            .collect();
        assert!(ends
            .iter()
            .all(|e| e.answered && !e.fault && !e.dropped_to_monitor));
        let entered = ends
            .iter()
            .filter(|e| e.transition == Transition::EnteredCommand)
            .count();
        assert_eq!(entered, 1);
        // UNACCEPTABLE -> BAD -> OK -> PERFECT.
        assert_eq!(k.totals().quality_changes, 3);
        assert_eq!(ends.iter().filter(|e| e.quality_changed).count(), 3);

        // No answers: PERFECT -> OK, still in command mode, then BAD and back to monitor.
        let mut m = Measurement::default();
        let dropped = loop {
            k.begin_cycle(&mut m, 0.0);
            let e = k.end_cycle();
            assert!(!e.answered);
            if e.dropped_to_monitor {
                break e;
            }
        };
        assert_eq!(
            dropped.transition,
            Transition::DroppedToMonitor(Quality::Bad)
        );
        let totals = CycleTotals {
            drops_to_monitor: 1,
            quality_changes: 5,
            sim_faults: 0,
        };
        assert_eq!(k.totals(), totals);

        // A limit stop in command mode is a drop too, without a session transition.
        for _ in 0..300 {
            cycle(&mut k, mirror(ControlMode::Position));
        }
        assert_eq!(k.session().state(), State::Command);
        let (e, end) = cycle_end(&mut k, |m| {
            let mut c = mirror(ControlMode::Position)(m);
            c.jnt_pos[1] += 0.1;
            c
        });
        assert!(matches!(e, Event::Stopped(_)), "{e:?}");
        assert!(end.dropped_to_monitor && end.answered);
        assert_eq!(end.transition, Transition::None);
        assert_eq!(k.totals().drops_to_monitor, 2);
    }

    #[test]
    fn the_cycle_clock_keeps_its_ticks_and_rephases_after_an_overrun() {
        let period = 1_000_000;
        let mut c = CycleClock::new(1_000, period);
        assert_eq!(c.due_ns(), 1_001_000);
        // Woken a quarter period late: not an overrun, the clock stays on its ticks.
        assert!(!c.sent(1_001_000 + period / 4, 1_001_000 + period / 4 + 10_000));
        assert_eq!(c.due_ns(), 2_001_000);
        // Later than that: an overrun, the next measurement a full period after this one.
        let send = 2_001_000 + 300_000;
        assert!(c.sent(send - 10_000, send));
        assert_eq!(c.due_ns(), send + period);
        assert!(!c.sent(send + period, send + period + 10_000));
        assert_eq!(c.due_ns(), send + 2 * period);
        assert_eq!(c.overruns(), 1);
    }
}

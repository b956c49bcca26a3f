//! The KUKA controller side of FRI around the simulated robot: what the robot does with a
//! command datagram in each control mode, how it holds in monitor mode, and what it puts
//! into the measurement. The protocol session (timing, quality, monitor/command) is
//! teleimp_fri::robot; this adds the robot.
//!
//! Control-mode changes, the hold in monitor mode and the clean stop are asked for over
//! FRI's KRL exchange block and served as the KRL program of krl/ serves them
//! ([`crate::krl`]): a mode changes only in monitor mode; a request in command mode is
//! refused, counted and echoed.
//!
//! As the KRC, the controller keeps the last value of every field a command leaves out
//! (only the mode's position, JNTPOS or CARTPOS, is required), refuses a change of cmdFlags
//! in command mode, reflects the last command's sendSeqCount, and reports its drives'
//! power: with the drives off (a scheduled phase, [`DrivesConfig`]) the brakes hold the
//! arm while the session goes on, the set-point still follows the commands, and the arm
//! moves to it when the drives return (the jump a remote that does not mirror causes).
//!
//! The controller's cycle is [`CycleClock`] (when measurements are due, its own overruns)
//! and [`Kuka::end_cycle`], which reports what each cycle changed ([`CycleEnd`]) and adds
//! it up ([`CycleTotals`]).

use nalgebra::{
    Isometry3, Matrix3, Rotation3, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};
use serde::Deserialize;
use teleimp_config::{Invalid, JointStiffness, Range, Validate};
use teleimp_fri::robot::{required_flags, Answer, QualityThresholds, RobotSession, Transition};
use teleimp_fri::{flags, Command, ControlMode, Measurement, Quality, State};

use crate::krl::{KrlAction, KrlProgram};
use crate::robot::{Control, Environment, RobotSim};

type V7 = SVector<f64, 7>;

/// What the KRL program sets while FRI is not commanding: the gains the robot holds with
/// in monitor mode, per control mode (robot-sim's `[krl]` table). Damping values are ratios
/// (FRI's normalised damping).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KrlDefaults {
    /// Nm/rad.
    pub joint_stiffness: JointStiffness,
    pub joint_damping: [f64; 7],
    /// N/m (x, y, z), Nm/rad (about x, y, z).
    pub cart_stiffness: [f64; 6],
    pub cart_damping: [f64; 6],
}

impl Default for KrlDefaults {
    fn default() -> Self {
        Self {
            joint_stiffness: JointStiffness::new([1000.0; 7]).expect("within the LWR's range"),
            joint_damping: [0.7; 7],
            cart_stiffness: [2000.0, 2000.0, 2000.0, 200.0, 200.0, 200.0],
            cart_damping: [0.7; 6],
        }
    }
}

impl Validate for KrlDefaults {
    fn validate(&self) -> Result<(), Invalid> {
        let damping = Range::closed(0.0, ranges::DAMPING, "");
        damping.check_each("joint_damping", &self.joint_damping)?;
        damping.check_each("cart_damping", &self.cart_damping)?;
        Range::closed(0.0, 5000.0, "").check_each("cart_stiffness", &self.cart_stiffness)
    }
}

/// When the drives are off (robot-sim's `[drives]` table): scheduled phases, for tests of
/// what a remote does while a lab's operator releases the enabling switch.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DrivesConfig {
    /// Phases with every drive unpowered, by robot-sim's timestamp (s since its start).
    pub off: Vec<DrivesOff>,
}

/// One phase with the drives off.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrivesOff {
    /// Start, s after robot-sim started.
    pub at_s: f64,
    /// Length, s.
    pub for_s: f64,
}

impl Validate for DrivesConfig {
    fn validate(&self) -> Result<(), Invalid> {
        for (i, p) in self.off.iter().enumerate() {
            Range::closed(0.0, 86_400.0, "s").check(format!("off[{i}].at_s"), p.at_s)?;
            Range::above(0.0, 3600.0, "s").check(format!("off[{i}].for_s"), p.for_s)?;
        }
        Ok(())
    }
}

impl DrivesConfig {
    /// Whether every drive is powered at `t_s`.
    pub fn powered_at(&self, t_s: f64) -> bool {
        !self
            .off
            .iter()
            .any(|p| t_s >= p.at_s && t_s < p.at_s + p.for_s)
    }
}

/// The fields of the active mode as the controller holds them: the KRL program's until a
/// command carries them, then the last one commanded.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Held {
    joint_stiffness: V7,
    joint_damping: V7,
    tau_add: V7,
    cart_stiffness: Vector6<f64>,
    cart_damping: Vector6<f64>,
    f_add: Vector6<f64>,
}

impl Held {
    fn krl(krl: &KrlDefaults) -> Self {
        Self {
            joint_stiffness: krl.joint_stiffness.get().into(),
            joint_damping: krl.joint_damping.into(),
            tau_add: V7::zeros(),
            cart_stiffness: krl.cart_stiffness.into(),
            cart_damping: krl.cart_damping.into(),
            f_add: Vector6::zeros(),
        }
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
    /// Cycles with a drive unpowered.
    pub drives_off_cycles: u64,
    /// Commands in command mode with the drives off that did not mirror the set-point.
    pub unmirrored_while_off: u64,
    /// Times the drives came back, and the largest distance from the arm to the set-point
    /// it then moved to: µrad on a joint, or µm at the flange in Cartesian impedance.
    pub power_returns: u64,
    pub power_return_step_micro: u64,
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
    /// A request the KRL program refused (its code): a mode in command mode, or no mode.
    ModeRefused(i32),
    /// The remote holds the KRL program in monitor mode (true) or lets it start again.
    Held(bool),
    /// The remote asked for a clean stop: friStop, friClose after the last echoes.
    Ending,
    /// The command broke a rule: the robot stopped and dropped to monitor mode.
    Stopped(LimitStop),
    Invalid(teleimp_fri::FriError),
    Late,
}

/// The rule a command broke (the controller stops the robot for it).
#[derive(Debug, Clone, PartialEq)]
pub enum LimitStop {
    /// cmdFlags changed in command mode (from, to).
    FlagsChanged(u32, u32),
    /// cmdFlags lack what the mode requires (the flags, the mode, what is missing).
    FlagsMissing(u32, ControlMode, u32),
    OutsideJointLimits(usize, f64),
    TooFast(usize),
    /// A field's entry out of its range (field, index, value, the range's top).
    OutOfRange(&'static str, usize, f32, f64),
    TorqueLimit(usize, f32),
    NotRigid,
    CartesianStep(f64, f64),
    AddedWrench,
}

impl std::fmt::Display for LimitStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::FlagsChanged(got, start) => write!(
                f,
                "cmdFlags {got:#06x} differ from {start:#06x} of command mode's start: they may \
                 change only in monitor mode"
            ),
            Self::FlagsMissing(got, mode, missing) => {
                write!(
                    f,
                    "cmdFlags {got:#06x} lack {missing:#06x}, required in {mode:?} mode"
                )
            }
            Self::OutsideJointLimits(i, q) => {
                write!(f, "jntPos[{i}] = {q} outside the joint limits")
            }
            Self::TooFast(i) => write!(
                f,
                "jntPos[{i}] steps faster than the joint's velocity limit"
            ),
            Self::OutOfRange(field, i, v, top) => write!(f, "{field}[{i}] = {v} outside 0..={top}"),
            Self::TorqueLimit(i, t) => write!(f, "addJntTrq[{i}] = {t} beyond the torque limit"),
            Self::NotRigid => write!(f, "cartPos is not a rigid transform"),
            Self::CartesianStep(step, turn) => {
                write!(f, "cartPos moves {step:.4} m / {turn:.4} rad in one cycle")
            }
            Self::AddedWrench => write!(f, "addTcpFT beyond its limits"),
        }
    }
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
    /// The fields the remote left out keep these.
    held: Held,
    period_s: f64,
    /// State and quality when the open cycle began.
    opened: (State, Quality),
    drives: DrivesConfig,
    /// Every drive powered in the open cycle.
    powered: bool,
    /// cmdFlags of the last command in monitor mode, and those latched when command mode
    /// began (they may change only in monitor mode).
    monitor_flags: u32,
    command_flags: u32,
    /// The KRL program (krl/teleimp_fri.src).
    program: KrlProgram,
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
            held: Held::krl(&krl),
            period_s,
            opened: (State::Monitor, Quality::Unacceptable),
            drives: DrivesConfig::default(),
            powered: true,
            monitor_flags: 0,
            command_flags: 0,
            program: KrlProgram::new(),
            totals: CycleTotals::default(),
        };
        k.hold();
        k
    }

    pub fn session(&self) -> &RobotSession {
        &self.session
    }

    /// When the drives are off.
    pub fn set_drives(&mut self, drives: DrivesConfig) {
        self.drives = drives;
    }

    /// Whether every drive is powered in the open cycle.
    pub fn powered(&self) -> bool {
        self.powered
    }

    /// The KRL program's state.
    pub fn program(&self) -> &KrlProgram {
        &self.program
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
        self.held = Held::krl(&self.krl);
        self.control = self.law();
    }

    /// The control law of the active mode around the FRI set-point, with the held fields.
    fn law(&self) -> Control {
        let h = &self.held;
        match self.session.control_mode() {
            ControlMode::Position | ControlMode::Other => Control::Position { q_d: self.q_fri },
            ControlMode::JntImp => Control::JointImpedance {
                q_d: self.q_fri,
                stiffness: h.joint_stiffness,
                damping: h.joint_damping,
                tau_add: h.tau_add,
            },
            ControlMode::CartImp => Control::CartesianImpedance {
                x_d: self.x_fri,
                stiffness: h.cart_stiffness,
                damping: h.cart_damping,
                f_add: h.f_add,
            },
        }
    }

    /// The joint stiffness the controller applies now, Nm/rad (0 outside joint impedance).
    pub fn joint_stiffness(&self) -> [f64; 7] {
        match self.control {
            Control::JointImpedance { stiffness, .. } => stiffness.into(),
            _ => [0.0; 7],
        }
    }

    /// How far the set-point the arm resumes with is from the arm: µrad on the worst joint,
    /// or µm at the flange in Cartesian impedance.
    fn set_point_distance_micro(&self) -> u64 {
        let d = match self.session.control_mode() {
            ControlMode::CartImp => {
                (self.x_fri.translation.vector - self.sim.flange().translation.vector).norm()
            }
            _ => (self.q_fri - self.sim.q).amax(),
        };
        (d * 1e6).round() as u64
    }

    /// Opens a cycle and fills its measurement.
    pub fn begin_cycle(&mut self, msr: &mut Measurement, timestamp: f64) {
        self.opened = (self.session.state(), self.session.quality());
        let powered = self.drives.powered_at(timestamp);
        if powered && !self.powered {
            let step = self.set_point_distance_micro();
            let t = &mut self.totals;
            t.power_returns += 1;
            t.power_return_step_micro = t.power_return_step_micro.max(step);
        }
        self.powered = powered;
        self.totals.drives_off_cycles += u64::from(!powered);
        msr.power = if powered { teleimp_fri::ALL_DRIVES } else { 0 };
        // The first measurement after friOpen: "not initialized" (friComm.h's INVALID).
        let initialized = self.session.counters().measurements > 0;
        msr.header.send_seq = self.session.begin_cycle();
        msr.header.refl_seq = self.session.last_command_seq();
        msr.timestamp = timestamp as f32;
        (msr.state, msr.quality) = if initialized {
            (self.session.state(), self.session.quality())
        } else {
            (State::Invalid, Quality::Invalid)
        };
        msr.miss_rate = self.session.miss_rate();
        msr.answer_rate = 1.0 - msr.miss_rate;
        msr.miss_counter = self.session.counters().misses as u32;
        msr.control = self.session.control_mode();
        let commanding = self.session.state() == State::Command;
        let perfect = self.session.quality() == Quality::Perfect;
        msr.krl.int[..4].copy_from_slice(&self.program.echo(commanding, perfect));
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
        let commanding = self.session.state() == State::Command;
        match self.program.serve(&cmd.krl.int, commanding) {
            KrlAction::None => {}
            KrlAction::ChangeMode(mode) => {
                self.session.request_mode(mode);
                self.hold();
                return Event::ModeChanged(mode);
            }
            KrlAction::Refused(code) => return Event::ModeRefused(code),
            KrlAction::Hold(held) => {
                if held {
                    self.session.fri_stop();
                    self.hold();
                }
                return Event::Held(held);
            }
            KrlAction::End => {
                self.session.fri_stop();
                self.hold();
                return Event::Ending;
            }
        }
        if self.session.state() != State::Command {
            self.monitor_flags = cmd.cmd_flags;
            return Event::None;
        }
        let (q_before, x_before) = (self.q_fri, self.x_fri);
        match self.apply(&cmd) {
            Ok(()) => {
                if !self.powered {
                    let moved = (self.q_fri - q_before).amax() > 1e-5
                        || (self.x_fri.translation.vector - x_before.translation.vector).norm()
                            > 1e-5;
                    self.totals.unmirrored_while_off += u64::from(moved);
                }
                Event::Applied
            }
            Err(why) => {
                self.session.limit_stop();
                self.hold();
                Event::Stopped(why)
            }
        }
    }

    /// Checks a command against the rules of the active mode and makes it the set-point;
    /// a field it leaves out keeps its last value.
    fn apply(&mut self, cmd: &Command) -> Result<(), LimitStop> {
        let mode = self.session.control_mode();
        if cmd.cmd_flags != self.command_flags {
            return Err(LimitStop::FlagsChanged(cmd.cmd_flags, self.command_flags));
        }
        let need = required_flags(mode);
        if cmd.cmd_flags & need != need {
            let missing = need & !cmd.cmd_flags;
            return Err(LimitStop::FlagsMissing(cmd.cmd_flags, mode, missing));
        }
        let has = |flag: u32| cmd.cmd_flags & flag != 0;
        let dt = self.period_s;
        let in_range = |v: f32, hi: f64| (0.0..=hi).contains(&(v as f64));
        let mut held = self.held;
        match mode {
            ControlMode::Position | ControlMode::Other | ControlMode::JntImp => {
                let q = V7::from(cmd.jnt_pos.map(f64::from));
                for i in 0..7 {
                    let jm = &self.sim.model.joints[i];
                    if q[i] < jm.lower || q[i] > jm.upper {
                        return Err(LimitStop::OutsideJointLimits(i, q[i]));
                    }
                    if (q[i] - self.q_fri[i]).abs() > jm.velocity * dt * 1.05 {
                        return Err(LimitStop::TooFast(i));
                    }
                }
                if mode == ControlMode::JntImp {
                    let k = &cmd.jnt_stiffness;
                    if let Some(i) = (0..7)
                        .find(|&i| has(flags::JNTSTIFF) && !in_range(k[i], ranges::JOINT_STIFFNESS))
                    {
                        let top = ranges::JOINT_STIFFNESS;
                        return Err(LimitStop::OutOfRange("jntStiffness", i, k[i], top));
                    }
                    let d = &cmd.jnt_damping;
                    if let Some(i) =
                        (0..7).find(|&i| has(flags::JNTDAMP) && !in_range(d[i], ranges::DAMPING))
                    {
                        let top = ranges::DAMPING;
                        return Err(LimitStop::OutOfRange("jntDamping", i, d[i], top));
                    }
                    let t = &cmd.add_jnt_trq;
                    if let Some(i) = (0..7).find(|&i| {
                        has(flags::JNTTRQ) && t[i].abs() as f64 > self.sim.model.joints[i].effort
                    }) {
                        return Err(LimitStop::TorqueLimit(i, t[i]));
                    }
                    let field = |v: &[f32; 7]| V7::from(v.map(f64::from));
                    if has(flags::JNTSTIFF) {
                        held.joint_stiffness = field(k);
                    }
                    if has(flags::JNTDAMP) {
                        held.joint_damping = field(d);
                    }
                    if has(flags::JNTTRQ) {
                        held.tau_add = field(t);
                    }
                }
                self.q_fri = q;
            }
            ControlMode::CartImp => {
                let x = from_3x4(&cmd.cart_pos).ok_or(LimitStop::NotRigid)?;
                let step = (x.translation.vector - self.x_fri.translation.vector).norm();
                let turn = (x.rotation * self.x_fri.rotation.inverse()).angle();
                if step > ranges::CART_SPEED * dt * 1.05
                    || turn > ranges::CART_ANGULAR_SPEED * dt * 1.05
                {
                    return Err(LimitStop::CartesianStep(step, turn));
                }
                let k = cmd.cart_stiffness;
                let k_max = |i: usize| {
                    if i < 3 {
                        ranges::CART_STIFFNESS_LIN
                    } else {
                        ranges::CART_STIFFNESS_ROT
                    }
                };
                if let Some(i) =
                    (0..6).find(|&i| has(flags::CARTSTIFF) && !in_range(k[i], k_max(i)))
                {
                    return Err(LimitStop::OutOfRange("cartStiffness", i, k[i], k_max(i)));
                }
                let d = cmd.cart_damping;
                if let Some(i) =
                    (0..6).find(|&i| has(flags::CARTDAMP) && !in_range(d[i], ranges::DAMPING))
                {
                    let top = ranges::DAMPING;
                    return Err(LimitStop::OutOfRange("cartDamping", i, d[i], top));
                }
                if has(flags::TCPFT) {
                    let f_add =
                        Vector6::from_fn(|i, _| cmd.add_tcp_ft[teleimp_fri::CART_ROWS[i]] as f64);
                    if Vector3::new(f_add[0], f_add[1], f_add[2]).norm() > ranges::ADD_FORCE
                        || Vector3::new(f_add[3], f_add[4], f_add[5]).norm() > ranges::ADD_TORQUE
                    {
                        return Err(LimitStop::AddedWrench);
                    }
                    held.f_add = f_add;
                }
                if has(flags::CARTSTIFF) {
                    held.cart_stiffness = Vector6::from_fn(|i, _| k[i] as f64);
                }
                if has(flags::CARTDAMP) {
                    held.cart_damping = Vector6::from_fn(|i, _| d[i] as f64);
                }
                self.x_fri = x;
            }
        }
        self.held = held;
        self.control = self.law();
        Ok(())
    }

    /// Closes the cycle (a miss if it went unanswered) and advances the robot by one
    /// period: what changed, added to the totals.
    pub fn end_cycle(&mut self) -> CycleEnd {
        let answered = self.session.answered();
        self.session.allow_start(self.program.may_start());
        self.program.cycle();
        let transition = self.session.end_cycle();
        // Entering command mode starts from where the robot is, with the flags of the
        // remote's commands so far; leaving it stops there.
        if transition != Transition::None {
            self.hold();
            self.command_flags = self.monitor_flags;
        }
        let q = self.sim.q;
        if self.powered {
            self.sim.step(self.period_s, &self.control, &self.env);
        } else {
            // The brakes hold the arm.
            self.sim.qd = V7::zeros();
        }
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
    use teleimp_fri::robot::mode_flags;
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
                cmd_flags: mode_flags(mode),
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
        assert_eq!(e, Event::ModeRefused(ControlMode::CartImp as i32));
        assert_eq!(k.session().control_mode(), ControlMode::JntImp);
        assert_eq!(k.session().state(), State::Command);
        let mut m = Measurement::default();
        k.begin_cycle(&mut m, 0.0);
        assert_eq!(m.krl.int, {
            let mut v = [0; 16];
            v[0] = 3; // active: joint impedance
            v[1] = 1; // one refusal
            v[2] = 2; // of Cartesian impedance
            v[3] = crate::krl::phase::COMMAND;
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
    fn the_first_measurement_is_not_initialized_then_monitor_mode() {
        let mut k = kuka();
        let mut m = Measurement::default();
        k.begin_cycle(&mut m, 0.0);
        assert_eq!((m.state, m.quality), (State::Invalid, Quality::Invalid));
        k.end_cycle();
        k.begin_cycle(&mut m, 0.001);
        assert_eq!(
            (m.state, m.quality),
            (State::Monitor, Quality::Unacceptable)
        );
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
            ..Default::default()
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

    /// Mirror answers until command mode, in `mode`, with `flags`.
    fn to_command_mode(k: &mut Kuka<Nothing>, mode: ControlMode, flags: u32) {
        for _ in 0..300 {
            cycle(k, |m| {
                let mut c = mirror(mode)(m);
                c.cmd_flags = flags;
                c
            });
        }
        assert_eq!(k.session().state(), State::Command);
    }

    #[test]
    fn a_command_that_leaves_fields_out_keeps_their_last_values() {
        let stiffness = |k: &Kuka<Nothing>| match k.control() {
            Control::JointImpedance {
                stiffness, damping, ..
            } => (stiffness[0], damping[0]),
            other => panic!("{other:?}"),
        };
        // JNTPOS alone (doJntImpedanceControl(q)): the KRL's stiffness and damping stay.
        let mut k = kuka();
        to_command_mode(&mut k, ControlMode::JntImp, flags::JNTPOS);
        let e = cycle(&mut k, |m| {
            let mut c = mirror(ControlMode::JntImp)(m);
            c.cmd_flags = flags::JNTPOS;
            c.jnt_stiffness = [6000.0; 7]; // not flagged: neither checked nor taken
            c
        });
        assert_eq!(e, Event::Applied);
        assert_eq!(stiffness(&k), (1000.0, 0.7));
        // JNTPOS | JNTSTIFF: the stiffness is taken, the damping kept.
        let mut k = kuka();
        to_command_mode(&mut k, ControlMode::JntImp, flags::JNTPOS | flags::JNTSTIFF);
        let e = cycle(&mut k, |m| {
            let mut c = mirror(ControlMode::JntImp)(m);
            c.cmd_flags = flags::JNTPOS | flags::JNTSTIFF;
            c.jnt_stiffness = [321.0; 7];
            c.jnt_damping = [0.1; 7];
            c
        });
        assert_eq!(e, Event::Applied);
        assert_eq!(stiffness(&k), (321.0, 0.7));
        assert_eq!(k.joint_stiffness(), [321.0; 7]);
        // Cartesian impedance with CARTPOS alone keeps the KRL's Cartesian stiffness.
        let mut k = kuka();
        to_command_mode(&mut k, ControlMode::CartImp, flags::CARTPOS);
        assert_eq!(
            cycle(&mut k, |m| {
                let mut c = mirror(ControlMode::CartImp)(m);
                c.cmd_flags = flags::CARTPOS;
                c
            }),
            Event::Applied
        );
        assert!(
            matches!(k.control(), Control::CartesianImpedance { stiffness, .. }
            if stiffness[0] == 2000.0)
        );
    }

    #[test]
    fn cmd_flags_may_change_only_in_monitor_mode() {
        let mut k = kuka();
        to_command_mode(&mut k, ControlMode::JntImp, flags::JNTPOS);
        let e = cycle(&mut k, mirror(ControlMode::JntImp)); // adds JNTSTIFF | JNTDAMP
        assert!(
            matches!(&e, Event::Stopped(why) if why.to_string().contains("only in monitor mode")),
            "{e:?}"
        );
        assert_eq!(k.session().state(), State::Monitor);
        // In monitor mode they change freely; command mode latches the new ones.
        to_command_mode(&mut k, ControlMode::JntImp, mode_flags(ControlMode::JntImp));
        assert_eq!(cycle(&mut k, mirror(ControlMode::JntImp)), Event::Applied);
    }

    #[test]
    fn measurements_reflect_the_last_command_received() {
        let mut k = kuka();
        let mut m = Measurement::default();
        k.begin_cycle(&mut m, 0.0);
        assert_eq!(m.header.refl_seq, 0);
        let mut cmd = mirror(ControlMode::Position)(&m);
        cmd.header = Header {
            send_seq: 4242,
            refl_seq: m.header.send_seq,
        };
        let mut buf = [0u8; CMD_SIZE];
        cmd.encode(&mut buf);
        k.on_datagram(&buf);
        k.end_cycle();
        k.begin_cycle(&mut m, 0.001);
        assert_eq!(m.header.refl_seq, 4242);
    }

    #[test]
    fn with_the_drives_off_the_brakes_hold_and_the_arm_jumps_to_a_set_point_that_moved() {
        // Drives off from 0.5 s for 0.2 s; the answers' time is the cycle's timestamp.
        let run = |mirror_while_off: bool| {
            let mut k = kuka();
            k.set_drives(DrivesConfig {
                off: vec![DrivesOff {
                    at_s: 0.5,
                    for_s: 0.2,
                }],
            });
            let mut powers = vec![];
            for i in 0..900 {
                let mut m = Measurement::default();
                k.begin_cycle(&mut m, i as f64 * 0.001);
                powers.push(m.power);
                let mut c = mirror(ControlMode::JntImp)(&m);
                if m.state == State::Command && (m.power == 0x7F || !mirror_while_off) {
                    // A remote moving joint 1 at 0.2 rad/s.
                    c.jnt_pos[0] += 0.0002;
                }
                c.header = Header {
                    send_seq: m.header.send_seq,
                    refl_seq: m.header.send_seq,
                };
                let mut buf = [0u8; CMD_SIZE];
                c.encode(&mut buf);
                k.on_datagram(&buf);
                let q0 = k.sim.q[0];
                k.end_cycle();
                if m.power != 0x7F {
                    assert_eq!(k.sim.q[0], q0, "the brakes hold the arm");
                }
            }
            assert_eq!(powers.iter().filter(|&&p| p == 0).count(), 200);
            assert_eq!(k.session().state(), State::Command);
            k.totals()
        };
        let good = run(true);
        assert_eq!((good.drives_off_cycles, good.power_returns), (200, 1));
        assert_eq!(good.unmirrored_while_off, 0);
        let bad = run(false);
        assert_eq!(bad.unmirrored_while_off, 200);
        // Mirrored, the set-point is where it was when the drives went off: the arm lags
        // it by the impedance's tracking error at 0.2 rad/s (about 15 mrad at 500 Nm/rad).
        // Not mirrored, it moved on 200 cycles of 0.2 mrad: 40 mrad more.
        let (b, g) = (bad.power_return_step_micro, good.power_return_step_micro);
        assert!(g < 20_000 && b > g + 39_000, "{bad:?} {good:?}");
        assert!(DrivesConfig::default().powered_at(1.0));
        let bad_phase = DrivesConfig {
            off: vec![DrivesOff {
                at_s: 1.0,
                for_s: 0.0,
            }],
        };
        assert_eq!(bad_phase.validate().unwrap_err().key, "off[0].for_s");
    }

    #[test]
    fn the_remote_holds_the_program_in_monitor_mode_and_ends_it_cleanly() {
        let mut k = kuka();
        to_command_mode(&mut k, ControlMode::Position, flags::JNTPOS);
        let with = |i: usize| {
            move |m: &Measurement| {
                let mut c = mirror(ControlMode::Position)(m);
                c.krl.int[i] = 1;
                c
            }
        };
        assert_eq!(cycle(&mut k, with(2)), Event::Held(true));
        assert_eq!(k.session().state(), State::Monitor);
        for _ in 0..400 {
            cycle(&mut k, with(2));
        }
        assert_eq!(
            k.session().state(),
            State::Monitor,
            "no friStart while held"
        );
        let mut m = Measurement::default();
        k.begin_cycle(&mut m, 0.0);
        assert_eq!(m.krl.int[3], crate::krl::phase::HELD);
        k.end_cycle();
        assert_eq!(
            cycle(&mut k, mirror(ControlMode::Position)),
            Event::Held(false)
        );
        to_command_mode(&mut k, ControlMode::Position, flags::JNTPOS);
        assert_eq!(k.session().counters().limit_stops, 0);
        // The clean stop: monitor mode, then the program ends half a second later.
        assert_eq!(cycle(&mut k, with(1)), Event::Ending);
        assert_eq!(k.session().state(), State::Monitor);
        let n = (1..2000).find(|_| {
            cycle(&mut k, with(1));
            k.program().ended()
        });
        assert_eq!(n, Some(crate::krl::CLOSE_AFTER_CYCLES as usize - 1));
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

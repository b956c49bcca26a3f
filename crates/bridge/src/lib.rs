//! The FRI remote's decisions, one robot tick at a time: what fri-bridge answers a
//! measurement with.
//!
//! - [`Config`]: the remote's settings (configs/fri-bridge/default.toml), validated with the
//!   built-in defaults alike;
//! - [`select_targets`]: which solver targets answer a measurement, and which solvers missed;
//! - [`Remote::tick`]: the soft switch's force (eq. 16-17), the blend of q_e and q_c or one
//!   solver alone or the held command, K_c clamped to the robot's range, the Cartesian
//!   baseline with its joint-velocity filter and held set-point, the mirror in monitor mode
//!   and the robot's safety layer ([`check_command`]);
//! - [`robot_state`]: the measurement in teleimp's conventions, as robot/state publishes it;
//!   [`Remote::published`] the answer as robot/command does, [`loop_trace`] its trace/loop;
//! - [`Cycle`]: fri-bridge from one answer to the next: each answer's [`TargetWait`] for its
//!   targets, which robot/state goes out when (the last one [`Published`]), what the next
//!   answer reads, what is counted, robot/command and trace/loop.
//!
//! Not for sockets, iceoryx2 or timing: processes/fri-bridge receives, waits, sends and
//! publishes; everything here is a function of its inputs and the remote's own state, and is
//! tested without either.

use std::net::SocketAddr;

use ipc_types::{
    command_flags as cf, remote_flags as rf, FriBridgeCounters, JointCommand, JointTarget,
    LoopTrace, RobotState,
};
use nalgebra::{Isometry3, Matrix6, Vector3};
use serde::Deserialize;
use teleimp_config::{Invalid, JointStiffness, Peer, Range, Spd6, Validate};
use teleimp_control::baseline::cartesian_stiffness_torque;
use teleimp_control::stiffness::spd_6x6;
use teleimp_control::switch::{blend, SoftSwitch, SwitchParams};
use teleimp_control::V7;
use teleimp_dsp::Biquad;
use teleimp_fri::limits;
use teleimp_fri::robot::mode_flags;
use teleimp_fri::{flags, Command, ControlMode, Header, Measurement, Quality, State};
use teleimp_robot_model::{LwrData, LwrModel, PayloadConfig};

mod cycle;
mod engage;
pub use cycle::{summary, Cycle, Published, TargetWait};
pub use engage::{blend7, Engagement};

/// What commands the robot in command mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Controller {
    /// The solvers' targets, blended by the soft switch (cms-cds-solver may run its
    /// cms-only variant), with K_c = k_cms K_s as joint stiffness.
    CmsCds,
    /// The original Tele-Impedance baseline: joint impedance with zero joint stiffness and
    /// the additional torque J^T K_h e_x - J^T D_c xd (needs joint-impedance mode).
    Cartesian,
}

/// The robot's control mode, as the remote asks for it over the KRL exchange block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    Position,
    JointImpedance,
    CartesianImpedance,
}

impl Mode {
    pub fn fri(self) -> ControlMode {
        match self {
            Mode::Position => ControlMode::Position,
            Mode::JointImpedance => ControlMode::JntImp,
            Mode::CartesianImpedance => ControlMode::CartImp,
        }
    }
}

/// Which solver targets answer a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Targets {
    /// Those computed from the previous measurement: the answer goes out at once, the
    /// solvers have the whole period, and the targets come one cycle (1 ms) late.
    PreviousTick,
    /// Those computed from this very measurement, waited for within `deadline_budget_us`.
    ThisTick,
}

impl Targets {
    /// The trace/loop flag that says which.
    pub fn flag(self) -> u64 {
        match self {
            Targets::PreviousTick => cf::TARGETS_OF_PREVIOUS_TICK,
            Targets::ThisTick => 0,
        }
    }
}

/// How the remote starts: engaged (the solvers' targets as soon as the robot is in command
/// mode: the simulated graphs) or disengaged (mirroring until `teleimp engage`: a real
/// robot).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    Engaged,
    Disengaged,
}

/// Where the soft switch takes the interaction force from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ForceSource {
    /// The robot's estimated external force (estExtTcpFT).
    Fri,
    /// sensors/ft while an F/T process publishes, else the robot's.
    Ft,
}

/// fri-bridge's configuration (configs/fri-bridge/default.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub bind: SocketAddr,
    /// The robot (its KUKA controller): measurements from anyone else are counted and
    /// neither read nor answered. An address alone takes any port of it.
    pub robot: Peer,
    pub targets: Targets,
    /// `this-tick` only: how long to wait for this tick's solver targets, us.
    pub deadline_budget_us: u64,
    /// Commands are kept this far inside the position limits, rad.
    pub position_margin_rad: f64,
    pub control_mode: Mode,
    /// Joint impedance: stiffness (Nm/rad) and damping ratios sent with every command.
    pub joint_stiffness: JointStiffness,
    pub joint_damping: [f64; 7],
    /// Cartesian impedance: stiffness (N/m x3, Nm/rad x3) and damping ratios.
    pub cart_stiffness: [f64; 6],
    pub cart_damping: [f64; 6],
    /// The soft switch between the solvers (eq. 16-17).
    pub switch: SwitchConfig,
    pub controller: Controller,
    pub cartesian: CartesianConfig,
    /// Engaged or disengaged at start ([`Engagement`]).
    pub start: Start,
    /// How long `teleimp engage` / `disengage` blend, s (unless the request says).
    pub engage_ramp_s: f64,
}

/// The `[cartesian]` table: the original Tele-Impedance baseline.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartesianConfig {
    /// K_h while no estimator publishes: 6x6 rows, symmetric positive definite.
    pub default_k_h: Spd6,
    /// Damping ratio of the Cartesian damping.
    pub damping_ratio: f64,
    /// What is on the flange (as robot-sim's).
    pub payload: PayloadConfig,
}

/// The `[switch]` table: the soft switch of eq. 16-17.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwitchConfig {
    /// Below f_0 the command is q_e exactly, above f_0 + f_c it is q_c exactly, N.
    pub f_0: f64,
    pub f_c: f64,
    /// Hysteresis of xi, as a fraction of its range.
    pub hysteresis: f64,
    /// Low-pass cutoff on the force, Hz.
    pub cutoff_hz: f64,
    pub force_source: ForceSource,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            bind: teleimp_fri::DEFAULT_REMOTE,
            robot: Peer::ip(std::net::Ipv4Addr::LOCALHOST.into()),
            targets: Targets::PreviousTick,
            deadline_budget_us: 400,
            position_margin_rad: 0.01,
            control_mode: Mode::Position,
            joint_stiffness: JointStiffness::new([1000.0; 7]).expect("within the LWR's range"),
            joint_damping: [0.7; 7],
            cart_stiffness: [2000.0, 2000.0, 2000.0, 200.0, 200.0, 200.0],
            cart_damping: [0.7; 6],
            switch: SwitchConfig::default(),
            controller: Controller::CmsCds,
            cartesian: CartesianConfig::default(),
            start: Start::Engaged,
            engage_ramp_s: 2.0,
        }
    }
}

impl Default for CartesianConfig {
    fn default() -> Self {
        Self {
            default_k_h: Spd6::new(teleimp_control::stiffness::DEFAULT_K_H)
                .expect("the built-in K_h is SPD"),
            damping_ratio: 0.7,
            payload: PayloadConfig::default(),
        }
    }
}

impl Default for SwitchConfig {
    fn default() -> Self {
        let d = SwitchParams::default();
        Self {
            f_0: d.f_0,
            f_c: d.f_c,
            hysteresis: d.hysteresis,
            cutoff_hz: d.cutoff_hz,
            force_source: ForceSource::Fri,
        }
    }
}

impl Validate for Config {
    fn validate(&self) -> Result<(), Invalid> {
        if self.deadline_budget_us > 900 {
            return Err(Invalid::new(
                "deadline_budget_us",
                "must leave time to answer within the 1 ms cycle (at most 900)",
            ));
        }
        Range::below(0.0, 0.5, "rad").check("position_margin_rad", self.position_margin_rad)?;
        if let Some(i) = (0..6).find(|&i| {
            let max = if i < 3 {
                limits::CART_STIFFNESS_LIN
            } else {
                limits::CART_STIFFNESS_ROT
            };
            !(0.0..=max).contains(&self.cart_stiffness[i])
        }) {
            return Err(Invalid::new(
                format!("cart_stiffness[{i}]"),
                "out of the robot's range",
            ));
        }
        let damping = Range::closed(0.0, limits::DAMPING, "");
        damping.check_each("joint_damping", &self.joint_damping)?;
        damping.check_each("cart_damping", &self.cart_damping)?;
        if self.controller == Controller::Cartesian && self.control_mode != Mode::JointImpedance {
            return Err(Invalid::new(
                "controller",
                "the cartesian controller runs in joint impedance mode (control_mode = \
                 \"joint-impedance\", or --control-mode joint-impedance)",
            ));
        }
        ENGAGE_RAMP_S.check("engage_ramp_s", self.engage_ramp_s)?;
        self.switch.validate().map_err(|e| e.within("switch"))?;
        self.cartesian.validate().map_err(|e| e.within("cartesian"))
    }
}

/// The ramps `teleimp engage` / `disengage` may ask for, s.
pub const ENGAGE_RAMP_S: Range = Range::closed(0.1, 60.0, "s");

impl Validate for SwitchConfig {
    fn validate(&self) -> Result<(), Invalid> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(self.f_0.is_finite() && self.f_0 >= 0.0) {
            return Err(Invalid::new("f_0", "must be a force >= 0 N"));
        }
        if !positive(self.f_c) {
            return Err(Invalid::new("f_c", "must be a force > 0 N"));
        }
        Range::below(0.0, 1.0, "").check("hysteresis", self.hysteresis)?;
        // Below Nyquist at 1 kHz.
        Range::open(0.0, 500.0, "Hz").check("cutoff_hz", self.cutoff_hz)?;
        Ok(())
    }
}

impl Validate for CartesianConfig {
    fn validate(&self) -> Result<(), Invalid> {
        Range::closed(0.0, 2.0, "").check("damping_ratio", self.damping_ratio)?;
        self.payload
            .payload()
            .map(|_| ())
            .map_err(|reason| Invalid::new("payload", reason.to_string()))
    }
}

impl CartesianConfig {
    /// The configured K_h.
    pub fn k_h(&self) -> Matrix6<f64> {
        teleimp_control::stiffness::matrix(&self.default_k_h)
    }
}

/// Cutoff of the Cartesian baseline's joint-velocity filter, Hz. Its damping acts on the
/// filtered difference of measured positions, held for a 1 ms cycle: at 50 Hz the filter's
/// lag made the baseline unstable on the simulated LWR about the flange axis (joint 7
/// carries 4e-4 kg m^2, so 20 Nm/rad rings near 35 Hz; measured in crates/experiment's
/// test `the_cartesian_baseline_holds_the_simulated_robot_still`).
pub const BASELINE_VELOCITY_HZ: f64 = 200.0;

/// Flags of a solver that missed this tick, in the order min-effort, CMS-CDS.
pub const MISSED: [u64; 2] = [cf::MISSED_MIN_EFFORT, cf::MISSED_CMS_CDS];

/// Whether `target` was computed from the robot/state of origin `origin_ns` (0: none yet).
pub fn computed_from(target: &JointTarget, origin_ns: u64) -> bool {
    origin_ns != 0 && target.header.origin_ns == origin_ns
}

/// The targets an answer uses, of the latest (min-effort, CMS-CDS): those computed from the
/// state of origin `wanted`. Returns them and the [`MISSED`] flags of the solvers that are
/// `running` but did not deliver one.
pub fn select_targets(
    latest: &[Option<JointTarget>; 2],
    wanted: u64,
    running: [bool; 2],
) -> ([Option<JointTarget>; 2], u64) {
    let used: [Option<JointTarget>; 2] =
        core::array::from_fn(|i| latest[i].filter(|t| computed_from(t, wanted)));
    let missed = (0..2)
        .filter(|&i| running[i] && used[i].is_none())
        .fold(0, |m, i| m | MISSED[i]);
    (used, missed)
}

/// What the remote reads besides the measurement, this tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct Inputs {
    /// The (min-effort, CMS-CDS) targets chosen by [`select_targets`].
    pub targets: [Option<JointTarget>; 2],
    /// The newest sensors/ft force, when a sample came since the last tick.
    pub ft_force: Option<[f64; 3]>,
    /// Whether an F/T process publishes at all (else the robot's force is used).
    pub ft_publishing: bool,
    /// The newest estimator/stiffness K_h (row-major), when one came since the last tick.
    pub k_h: Option<[f64; 36]>,
    /// The Cartesian baseline's set-point, the operator's reference (None: the flange pose
    /// held since command mode began; fri-bridge reads no reference).
    pub x_d: Option<Isometry3<f64>>,
}

/// The remote's answer to one measurement.
#[derive(Debug, Clone, Copy)]
pub struct Answer {
    /// The datagram's content, ready to encode.
    pub command: Command,
    /// The joint command, after the safety layer, rad.
    pub q: [f64; 7],
    /// The joint stiffness sent, Nm/rad (0 for the Cartesian baseline).
    pub stiffness: [f64; 7],
    /// The baseline's additional joint torque, Nm (0 otherwise).
    pub add_torque: [f64; 7],
    /// The soft switch's blend factor (eq. 17).
    pub xi: f64,
    /// The share of q_c (cms-cds-solver's target) in q: xi when both targets came, 1 with
    /// q_c alone, 0 without it (q_e alone, the last command held, monitor mode, the
    /// Cartesian baseline). cms-cds-solver fits k_cms to the self-motion that is executed.
    pub q_c_share: f64,
    /// [`cf`] bits: what the safety layer changed, and MIRRORED in monitor mode.
    pub safety: u64,
}

/// The remote: its configuration, the robot model of the baseline, and what it carries
/// from one tick to the next.
pub struct Remote {
    cfg: Config,
    /// The control mode asked for.
    pub(crate) mode: ControlMode,
    switch: SoftSwitch,
    model: LwrModel,
    model_data: LwrData,
    k_h: Matrix6<f64>,
    qd_filters: [Biquad; 7],
    last_msr_q: Option<V7>,
    x_hold: Option<Isometry3<f64>>,
    last_ft: Option<[f64; 3]>,
    last_q: Option<[f64; 7]>,
    /// The joint stiffness of the last answer.
    last_stiffness: [f64; 7],
    last_cart: Option<[f32; 12]>,
    engagement: Engagement,
    /// sendSeqCount of the last answer: the remote counts its own datagrams.
    send_seq: u16,
}

impl Remote {
    /// A remote that has answered nothing yet.
    pub fn new(cfg: Config) -> Result<Self, Invalid> {
        cfg.validate()?;
        let payload = cfg
            .cartesian
            .payload
            .payload()
            .map_err(|r| Invalid::new("cartesian.payload", r.to_string()))?;
        let k_h = cfg.cartesian.k_h();
        Ok(Self {
            mode: cfg.control_mode.fri(),
            switch: SoftSwitch::new(SwitchParams {
                f_0: cfg.switch.f_0,
                f_c: cfg.switch.f_c,
                hysteresis: cfg.switch.hysteresis,
                cutoff_hz: cfg.switch.cutoff_hz,
                rate_hz: 1000.0,
            }),
            model: teleimp_robot_model::lwr4plus_with(payload),
            model_data: LwrData::default(),
            k_h,
            qd_filters: [Biquad::butterworth_lowpass(BASELINE_VELOCITY_HZ, 1000.0); 7],
            last_msr_q: None,
            x_hold: None,
            last_ft: None,
            last_q: None,
            last_stiffness: cfg.joint_stiffness.get(),
            last_cart: None,
            engagement: Engagement::new(cfg.start == Start::Engaged),
            send_seq: 0,
            cfg,
        })
    }

    /// Ramp to engaged or disengaged over `ramp_s` (None: the configured engage_ramp_s).
    pub fn request_engagement(&mut self, engage: bool, ramp_s: Option<f64>) {
        let ramp = ramp_s
            .filter(|&r| ENGAGE_RAMP_S.contains(r))
            .unwrap_or(self.cfg.engage_ramp_s);
        self.engagement.request(engage, ramp);
    }

    pub fn engagement(&self) -> &Engagement {
        &self.engagement
    }

    /// Whether the answer to `msr` may be anything but the mirror, as KUKA's remote library
    /// decides it (`doPositionControl`, `doJntImpedanceControl`: command mode and
    /// `isPowerOn()`), and only in the control mode this remote asked for, with a quality
    /// the robot measured (not INVALID).
    pub fn commanding(&self, msr: &Measurement) -> bool {
        msr.state == State::Command
            && msr.quality != Quality::Invalid
            && msr.drives_powered()
            && msr.control == self.mode
    }

    /// [`remote_flags`](ipc_types::remote_flags) of `msr` and of this remote now.
    pub fn state_flags(&self, msr: &Measurement) -> u64 {
        let in_command = msr.state == State::Command;
        let mut f = u64::from(msr.nonfinite_optional()) & rf::NONFINITE_OPTIONAL;
        if !msr.drives_powered() {
            f |= rf::DRIVES_OFF;
        }
        if in_command && msr.control != self.mode {
            f |= rf::MODE_MISMATCH;
        }
        if self.engagement.disengaged() {
            f |= rf::DISENGAGED;
        }
        if msr.state == State::Invalid || msr.quality == Quality::Invalid {
            f |= rf::INVALID;
        }
        f
    }

    /// `msr` as robot/state publishes it (read at `recv_ns`), with this remote's flags and
    /// engagement.
    pub fn state(&self, msr: &Measurement, recv_ns: u64) -> RobotState {
        RobotState {
            remote_flags: self.state_flags(msr),
            engaged: self.engagement.share(),
            ..robot_state(msr, recv_ns)
        }
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// `answer` as robot/command publishes it, in this remote's control mode and with its
    /// joint damping (stamps left to the caller).
    pub fn published(&self, answer: &Answer) -> JointCommand {
        answer.joint_command(self.mode, &self.cfg.joint_damping)
    }

    /// The answer to `msr`. The mirror of the robot (cmdJntPos + cmdJntPosFriOffset, as
    /// KUKA's remote library sends it) unless [`Remote::commanding`]: in monitor mode, with
    /// a drive unpowered, in another control mode than the one asked for, and while
    /// disengaged. Otherwise q = (1 - xi) q_e + xi q_c from the chosen targets (one alone
    /// if only one came, else the last command held), with K_c = k_cms K_s from the
    /// CMS-CDS target (else the configured stiffness), blended from the mirror by the
    /// engagement and made safe by [`check_command`]; the Cartesian baseline's torque
    /// instead when it is the controller. The remote counts its own datagrams
    /// (sendSeqCount) and reflects the measurement's.
    pub fn tick(&mut self, msr: &Measurement, inputs: &Inputs) -> Answer {
        let in_command = msr.state == State::Command;
        let commanding = self.commanding(msr);
        let cartesian = self.cfg.controller == Controller::Cartesian;
        let used = &inputs.targets;
        let dt = if msr.desired_cmd_sample_time.is_finite() && msr.desired_cmd_sample_time > 0.0 {
            msr.desired_cmd_sample_time as f64
        } else {
            0.001
        };
        if commanding {
            self.engagement.advance(dt);
        }
        let share = if commanding {
            self.engagement.share()
        } else {
            0.0
        };

        // The interaction force for the soft switch (eq. 16-17), filtered every tick.
        if let Some(f) = inputs.ft_force {
            self.last_ft = Some(f);
        }
        let force = match (self.cfg.switch.force_source, self.last_ft) {
            (ForceSource::Ft, Some(f)) if inputs.ft_publishing => Vector3::from(f),
            _ => {
                let f = &msr.est_ext_tcp_ft;
                Vector3::new(f[0] as f64, f[1] as f64, f[2] as f64)
            }
        };
        let xi = self
            .switch
            .update(&force.map(|v| if v.is_finite() { v } else { 0.0 }));

        let mirrored: [f64; 7] =
            core::array::from_fn(|i| (msr.cmd_jnt_pos[i] + msr.cmd_jnt_pos_fri_offset[i]) as f64);
        let fresh_q = |i: usize| used[i].map(|t| V7::from(t.q));
        let measured = msr.quality != Quality::Invalid;
        let mut why_mirrored = match (
            in_command && measured,
            msr.drives_powered(),
            msr.control == self.mode,
        ) {
            (false, ..) => cf::MIRRORED,
            (true, false, _) => cf::MIRRORED | cf::DRIVES_OFF,
            (true, true, false) => cf::MIRRORED | cf::MODE_MISMATCH,
            (true, true, true) => 0,
        };
        if commanding && share == 0.0 {
            why_mirrored |= cf::MIRRORED | cf::DISENGAGED;
        }
        let (desired, q_c_share) = if why_mirrored != 0 {
            (mirrored, 0.0)
        } else {
            let (q, q_c_share) = match (fresh_q(0), fresh_q(1)) {
                (Some(q_e), Some(q_c)) => (Some(blend(&q_e, &q_c, xi)), xi),
                (Some(q), None) => (Some(q), 0.0),
                (None, Some(q)) => (Some(q), 1.0),
                (None, None) => (None, 0.0),
            };
            let q_solvers = q.map(Into::into).unwrap_or(self.last_q.unwrap_or(mirrored));
            (blend7(&mirrored, &q_solvers, share), q_c_share * share)
        };
        let k_solvers: [f64; 7] = match used[1] {
            Some(t) if !cartesian => core::array::from_fn(|i| {
                let k = t.joint_stiffness[i];
                if k.is_finite() {
                    k.clamp(0.0, limits::JOINT_STIFFNESS)
                } else {
                    self.cfg.joint_stiffness.get()[i]
                }
            }),
            _ if cartesian => [0.0; 7],
            _ => self.cfg.joint_stiffness.get(),
        };
        // Engaged or ramping: blended from the configured stiffness; held while the answer
        // mirrors in command mode (drives off, another mode), so nothing steps on return.
        let stiffness = if commanding {
            blend7(&self.cfg.joint_stiffness.get(), &k_solvers, share)
        } else if in_command {
            self.last_stiffness
        } else if cartesian {
            [0.0; 7]
        } else {
            k_solvers
        };
        self.last_stiffness = stiffness;
        let reference = self.last_q.unwrap_or(mirrored);
        let (q_cmd, safety) = if why_mirrored == 0 {
            check_command(&desired, &reference, dt, self.cfg.position_margin_rad)
        } else {
            (desired, 0)
        };
        self.last_q = Some(q_cmd);

        // Cartesian set-point: the mirrored frame (the forward kinematics of the mirrored
        // joints if the robot's frames came non-finite), held while commanding.
        let mut mirrored_cart = compose_3x4(&msr.cmd_cart_pos, &msr.cmd_cart_pos_fri_offset);
        if !mirrored_cart.iter().all(|v| v.is_finite()) {
            mirrored_cart = self.last_cart.unwrap_or_else(|| self.frame_of(&mirrored));
        }
        let cart = if commanding {
            *self.last_cart.get_or_insert(mirrored_cart)
        } else {
            mirrored_cart
        };
        self.last_cart = commanding.then_some(cart);

        let active = cartesian && commanding && share > 0.0;
        let add_torque = self
            .baseline_torque(msr, dt, inputs.k_h, inputs.x_d, active)
            .map(|t| t * share);

        self.send_seq = teleimp_fri::seq_next(self.send_seq);
        let mut command = Command {
            header: Header {
                send_seq: self.send_seq,
                refl_seq: msr.header.send_seq,
            },
            cmd_flags: mode_flags(self.mode) | if cartesian { flags::JNTTRQ } else { 0 },
            add_jnt_trq: add_torque.map(|v| v as f32),
            jnt_pos: q_cmd.map(|v| v as f32),
            cart_pos: cart,
            jnt_stiffness: stiffness.map(|v| v as f32),
            jnt_damping: self.cfg.joint_damping.map(|v| v as f32),
            cart_stiffness: self.cfg.cart_stiffness.map(|v| v as f32),
            cart_damping: self.cfg.cart_damping.map(|v| v as f32),
            ..Default::default()
        };
        // Ask the KRL program for the configured mode (it changes only in monitor mode).
        command.krl.int[0] = self.mode as i32;
        Answer {
            command,
            q: q_cmd,
            stiffness,
            add_torque,
            xi,
            q_c_share: if cartesian { 0.0 } else { q_c_share },
            safety: safety | why_mirrored,
        }
    }

    /// The flange frame of joint positions `q`, 3x4 row-major.
    fn frame_of(&mut self, q: &[f64; 7]) -> [f32; 12] {
        let (model, data) = (&self.model, &mut self.model_data);
        teleimp_robot_model::forward_kinematics(model, data, &V7::from(*q));
        let m = teleimp_robot_model::frame_pose(model, data, model.tip).to_homogeneous();
        core::array::from_fn(|i| m[(i / 4, i % 4)] as f32)
    }

    /// The Cartesian baseline: tau = J^T K_h e_x - J^T D_c J qd around `x_d`, else the
    /// flange pose held since command mode began; the joint velocity is the measured
    /// position's difference, low-passed at [`BASELINE_VELOCITY_HZ`]. Zero when `active` is false or the measurement is not finite.
    fn baseline_torque(
        &mut self,
        msr: &Measurement,
        dt: f64,
        k_h: Option<[f64; 36]>,
        x_d: Option<Isometry3<f64>>,
        active: bool,
    ) -> [f64; 7] {
        let q_msr = V7::from(msr.msr_jnt_pos.map(f64::from));
        let qd = match self.last_msr_q {
            Some(prev) => V7::from_fn(|i, _| self.qd_filters[i].step((q_msr[i] - prev[i]) / dt)),
            None => V7::zeros(),
        };
        self.last_msr_q = Some(q_msr);
        if let Some(k) = k_h {
            self.k_h = spd_6x6(&k).unwrap_or(self.k_h);
        }
        if !active || !q_msr.iter().all(|v| v.is_finite()) {
            if msr.state != State::Command {
                self.x_hold = None;
            }
            return [0.0; 7];
        }
        let (model, data) = (&self.model, &mut self.model_data);
        let held = *self.x_hold.get_or_insert_with(|| {
            teleimp_robot_model::forward_kinematics(model, data, &q_msr);
            teleimp_robot_model::frame_pose(model, data, model.tip)
        });
        let x_d = x_d.unwrap_or(held);
        let tau = cartesian_stiffness_torque(
            model,
            data,
            &q_msr,
            &qd,
            &x_d,
            &self.k_h,
            self.cfg.cartesian.damping_ratio,
        );
        core::array::from_fn(|i| if tau[i].is_finite() { tau[i] } else { 0.0 })
    }
}

impl Answer {
    /// Whether the safety layer had to change the command (non-finite, outside the
    /// position or velocity limits); a mirrored answer in monitor mode is not a change.
    pub fn intervened(&self) -> bool {
        self.safety & (cf::NON_FINITE | cf::POSITION_CLAMPED | cf::VELOCITY_CLAMPED) != 0
    }

    /// The answer as robot/command publishes it (stamps left to the caller).
    pub fn joint_command(&self, mode: ControlMode, damping: &[f64; 7]) -> JointCommand {
        let jnt_imp = mode == ControlMode::JntImp;
        JointCommand {
            fri_seq: self.command.header.refl_seq as u64,
            flags: self.command.cmd_flags as u64,
            mode: mode as u64,
            q: self.q,
            stiffness: if jnt_imp { self.stiffness } else { [0.0; 7] },
            xi: self.xi,
            q_c_share: self.q_c_share,
            add_torque: self.add_torque,
            damping: if jnt_imp { *damping } else { [0.0; 7] },
            safety: self.safety,
            ..Default::default()
        }
    }
}

/// fri-bridge's command line: its configuration file and the flags that override it.
#[cfg(feature = "clap")]
#[derive(Debug, Clone, clap::Args)]
pub struct Overrides {
    /// TOML configuration (see configs/fri-bridge/default.toml); built-in defaults otherwise.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// UDP address to receive measurements on; overrides the configuration.
    #[arg(long)]
    pub bind: Option<SocketAddr>,
    /// The robot's address, ADDR:PORT or ADDR (any port): measurements from anyone else
    /// are ignored; overrides the configuration.
    #[arg(long, value_name = "ADDR[:PORT]")]
    pub robot: Option<Peer>,
    /// Robot control mode to ask for (in monitor mode); overrides the configuration.
    #[arg(long, value_enum)]
    pub control_mode: Option<Mode>,
    /// Which controller commands the robot; overrides the configuration.
    #[arg(long, value_enum)]
    pub controller: Option<Controller>,
    /// Which solver targets answer a measurement; overrides the configuration's `targets`
    /// (also from the environment, for a whole graph: tools/soak/run.sh --targets).
    #[arg(long, value_enum, env = "TELEIMP_BRIDGE_TARGETS")]
    pub targets: Option<Targets>,
    /// Engaged or disengaged at start (a real robot: disengaged, then `teleimp engage`);
    /// overrides the configuration.
    #[arg(long, value_enum)]
    pub start: Option<Start>,
    /// Allow a --bind or --robot address that is not loopback (the FRI network of a real
    /// KRC); without it such an address is refused.
    #[arg(long)]
    pub allow_remote: bool,
}

#[cfg(feature = "clap")]
impl Overrides {
    /// The remote of the configuration (or the defaults) with the flags applied, validated
    /// with them.
    pub fn remote(&self) -> Result<Remote, teleimp_config::ConfigError> {
        let cfg: Config = teleimp_config::load_validated(self.config.as_deref(), "fri-bridge")?;
        self.apply(cfg)
    }

    /// The remote of `cfg` (a validated configuration, e.g. one stored in a recording) with
    /// the flags applied, validated with them.
    pub fn apply(&self, mut cfg: Config) -> Result<Remote, teleimp_config::ConfigError> {
        cfg.bind = self.bind.unwrap_or(cfg.bind);
        cfg.robot = self.robot.unwrap_or(cfg.robot);
        cfg.control_mode = self.control_mode.unwrap_or(cfg.control_mode);
        cfg.controller = self.controller.unwrap_or(cfg.controller);
        cfg.start = self.start.unwrap_or(cfg.start);
        cfg.targets = self.targets.unwrap_or(cfg.targets);
        let refused = |key: &str, reason: String| teleimp_config::ConfigError {
            file: "configuration and options".into(),
            line: None,
            key: key.into(),
            reason,
        };
        if !self.allow_remote {
            if !cfg.bind.ip().is_loopback() {
                let reason = format!(
                    "{} is not a loopback address (add --allow-remote for the FRI network of \
                     a real KRC)",
                    cfg.bind
                );
                return Err(refused("bind", reason));
            }
            if !cfg.robot.ip.is_loopback() {
                let reason = format!(
                    "{} is not a loopback address (add --allow-remote for a real KRC)",
                    cfg.robot.ip
                );
                return Err(refused("robot", reason));
            }
        }
        Remote::new(cfg).map_err(|e| refused(&e.key, e.reason))
    }
}

/// When each step of one answer happened, CLOCK_MONOTONIC ns (0: it did not happen).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stamps {
    /// The measurement's arrival in the kernel, and its read.
    pub kernel_rx_ns: u64,
    pub recv_ns: u64,
    /// This measurement's robot/state published (this-tick only).
    pub state_published_ns: u64,
    /// Per solver: the target computed from the wanted state read.
    pub target_rx_ns: [u64; 2],
    /// The targets chosen (or the budget ran out), the answer encoded, handed to the kernel.
    pub targets_ns: u64,
    pub answer_ready_ns: u64,
    pub sent_ns: u64,
}

/// trace/loop of one answer: its stamps, the solvers' own stamps of the targets `used`,
/// `flags` ([`cf`]) and the bridge's totals so far.
pub fn loop_trace(
    fri_seq: u16,
    s: &Stamps,
    used: &[Option<JointTarget>; 2],
    flags: u64,
    totals: &FriBridgeCounters,
) -> LoopTrace {
    let of = |f: fn(&JointTarget) -> u64| [0, 1].map(|i| used[i].as_ref().map_or(0, f));
    let mut trace = LoopTrace {
        fri_seq: fri_seq as u64,
        recv_ns: s.recv_ns,
        state_published_ns: s.state_published_ns,
        targets_ns: s.targets_ns,
        sent_ns: s.sent_ns,
        latency_ns: s.sent_ns.saturating_sub(s.recv_ns),
        flags,
        deadline_misses: totals.deadline_misses,
        kernel_rx_ns: s.kernel_rx_ns,
        solver_woken_ns: of(|t| t.woken_ns),
        solver_done_ns: of(|t| t.header.stamp_ns),
        target_rx_ns: s.target_rx_ns,
        answer_ready_ns: s.answer_ready_ns,
        stale_skipped: totals.stale_skipped,
        ..Default::default()
    };
    trace.header.stamp_ns = s.sent_ns;
    trace.header.origin_ns = s.recv_ns;
    trace
}

/// The robot's safety layer: makes `desired` safe to send. Non-finite entries keep the
/// previous command, positions stay `margin` inside the limits, and each step stays within
/// the velocity limit over `dt`. Returns the command and the [`cf`] bits of what changed.
pub fn check_command(
    desired: &[f64; 7],
    previous: &[f64; 7],
    dt: f64,
    margin: f64,
) -> ([f64; 7], u64) {
    let mut q = *desired;
    let mut safety = 0;
    for i in 0..7 {
        if !q[i].is_finite() {
            q[i] = previous[i];
            safety |= cf::NON_FINITE;
        }
        let limit = limits::POSITION[i] - margin;
        if q[i].abs() > limit {
            q[i] = q[i].clamp(-limit, limit);
            safety |= cf::POSITION_CLAMPED;
        }
        let max_step = limits::VELOCITY[i] * dt;
        let step = q[i] - previous[i];
        if step.abs() > max_step {
            q[i] = previous[i] + step.clamp(-max_step, max_step);
            safety |= cf::VELOCITY_CLAMPED;
        }
    }
    (q, safety)
}

/// a * b of two 3x4 row-major frames (FRI's cmdCartPos and its FRI offset).
pub fn compose_3x4(a: &[f32; 12], b: &[f32; 12]) -> [f32; 12] {
    core::array::from_fn(|i| {
        let (r, c) = (i / 4, i % 4);
        let mut v: f32 = (0..3).map(|k| a[r * 4 + k] * b[k * 4 + c]).sum();
        if c == 3 {
            v += a[r * 4 + 3];
        }
        v
    })
}

/// The measurement in teleimp's conventions (wrench and Jacobian rows x y z rx ry rz,
/// 4x4 pose), stamped `recv_ns`. The optional fields that came non-finite
/// ([`Measurement::nonfinite_optional`]) are 0 here (the pose the identity): robot/state
/// carries no NaN. [`Remote::state`] adds the remote's flags.
pub fn robot_state(m: &Measurement, recv_ns: u64) -> RobotState {
    let bad = m.nonfinite_optional();
    let clean = |group: u32, v: f32| {
        if bad & group != 0 || !v.is_finite() {
            0.0
        } else {
            v as f64
        }
    };
    use teleimp_fri::optional as opt;
    let mut s = RobotState {
        fri_seq: m.header.send_seq as u64,
        fri_state: m.state as u64,
        fri_quality: m.quality as u64,
        control_mode: m.control as u64,
        power: m.power as u64,
        fri_time: clean(opt::INTERFACE, m.timestamp),
        fri_stats: [m.answer_rate, m.latency, m.jitter, m.miss_rate]
            .map(|v| clean(opt::INTERFACE, v)),
        fri_miss_counter: m.miss_counter as u64,
        remote_flags: u64::from(bad),
        ..Default::default()
    };
    s.header.stamp_ns = recv_ns;
    s.header.origin_ns = recv_ns;
    for i in 0..7 {
        s.q[i] = m.msr_jnt_pos[i] as f64;
        s.q_cmd[i] = (m.cmd_jnt_pos[i] + m.cmd_jnt_pos_fri_offset[i]) as f64;
        s.tau[i] = m.msr_jnt_trq[i] as f64;
        s.tau_ext[i] = m.est_ext_jnt_trq[i] as f64;
        s.gravity[i] = clean(opt::GRAVITY, m.gravity[i]);
    }
    for (r, &fri_r) in teleimp_fri::CART_ROWS.iter().enumerate() {
        s.ext_wrench[r] = clean(opt::EXT_TCP_FT, m.est_ext_tcp_ft[fri_r]);
        for c in 0..7 {
            s.jacobian[r * 7 + c] = clean(opt::JACOBIAN, m.jacobian[fri_r * 7 + c]);
        }
    }
    if bad & opt::CART_POS == 0 {
        for (i, v) in m.msr_cart_pos.iter().enumerate() {
            s.pose[i] = *v as f64;
        }
    } else {
        (s.pose[0], s.pose[5], s.pose[10]) = (1.0, 1.0, 1.0);
    }
    s.pose[15] = 1.0;
    for (d, v) in s.mass_matrix.iter_mut().zip(m.mass_matrix.iter()) {
        *d = clean(opt::MASS_MATRIX, *v);
    }
    s
}

#[cfg(test)]
mod tests;

//! The fixed-layout samples that teleimp's processes exchange over iceoryx2, the service
//! names and quality-of-service settings they are created with, and the one clock they all
//! stamp with.
//!
//! Every sample is `#[repr(C)]`, `ZeroCopySend` with an explicit type name and
//! `bytemuck::Pod` (which proves there is no padding), and holds only 8-byte scalars and
//! fixed arrays of them, so that its bytes are also its ROS 2 CDR encoding (see
//! RECORDING.md of the design). Matrices are row-major. Each definition is wrapped in
//! [`described!`], which also derives a field-by-field description ([`schema`]) that the
//! recorder turns into ros2msg schemas, so the layout is written once.
//!
//! This crate is not for logic: no IPC ports, no algorithms, no process code. It is the
//! contract between processes, and changing a layout here changes the wire format.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;

pub mod clock;
pub mod control;
pub mod schema;
pub mod services;

pub use clock::monotonic_ns;
pub use control::{BridgeCommand, EstimatorCommand};

/// Number of robot joints (KUKA LWR 4+).
pub const N_JOINTS: usize = 7;
/// Number of EMG channels.
pub const N_EMG: usize = 8;
/// Number of process-specific counters in a heartbeat.
pub const HEARTBEAT_COUNTERS: usize = 24;

described! {
/// The header every sample starts with.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::Header")]
pub struct Header {
    /// Per publisher, +1 each sample, starting at 0.
    pub seq: u64,
    /// CLOCK_MONOTONIC ns when the data was acquired or computed.
    pub stamp_ns: u64,
    /// stamp_ns of the measurement this sample was ultimately computed from.
    pub origin_ns: u64,
}
}

/// Access to the common header, implemented by every sample type.
pub trait Sample: Pod + ZeroCopySend + schema::Described + core::fmt::Debug {
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

/// Code that is generic over the sample type, run for a type known only by name (see
/// [`visit_sample_type`]).
pub trait SampleVisitor {
    type Output;
    fn visit<T: Sample>(self) -> Self::Output;
}

macro_rules! samples {
    ($($t:ident),* $(,)?) => {
        $(impl Sample for $t {
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        })*

        /// Every sample type, for tools that handle all of them (the recorder).
        pub const SAMPLE_TYPES: &[schema::StructDesc] =
            &[$(<$t as schema::Described>::DESC),*];

        /// Runs `visitor` for the sample type whose Rust name (its [`schema::StructDesc`]
        /// name) is `name`; `None` if no sample type has that name.
        pub fn visit_sample_type<V: SampleVisitor>(name: &str, visitor: V) -> Option<V::Output> {
            $(if name == <$t as schema::Described>::DESC.name {
                return Some(visitor.visit::<$t>());
            })*
            None
        }
    };
}

described! {
/// Raw EMG of the 8 channels, one sample of the 2 kHz stream (volts at the electrode).
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::EmgSample")]
pub struct EmgSample {
    pub header: Header,
    pub raw: [f64; N_EMG],
}
}

described! {
/// Force/torque at the sensor, sensor frame, N and Nm.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::Wrench")]
pub struct Wrench {
    pub header: Header,
    pub force: [f64; 3],
    pub torque: [f64; 3],
}
}

/// Bits of [`MocapFrame::valid_mask`].
pub mod mocap_valid {
    pub const WRIST: u64 = 1;
    pub const ELBOW: u64 = 2;
    pub const SHOULDER: u64 = 4;
}

described! {
/// One motion-capture frame of the operator's arm, mocap world frame, metres.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::MocapFrame")]
pub struct MocapFrame {
    pub header: Header,
    /// Homogeneous 4x4 wrist pose, row-major.
    pub wrist_pose: [f64; 16],
    pub elbow: [f64; 3],
    pub shoulder: [f64; 3],
    /// Which markers were seen in this frame, bits of [`mocap_valid`].
    pub valid_mask: u64,
}
}

described! {
/// The operator's estimated endpoint stiffness.
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::StiffnessEstimate")]
pub struct StiffnessEstimate {
    pub header: Header,
    /// Normalised muscle activations P (eq. 1).
    pub activation: [f64; N_EMG],
    /// Principal translational stiffnesses sigma (eq. 1-2), N/m.
    pub sigma: [f64; 3],
    /// 6x6 endpoint stiffness K_h, row-major.
    pub k_h: [f64; 36],
    /// Time derivative of K_h, row-major, per second.
    pub k_h_dot: [f64; 36],
    /// Identifies the estimator instance that produced the sample (hot-swap).
    pub instance: u64,
}
}

impl Default for StiffnessEstimate {
    fn default() -> Self {
        Zeroable::zeroed()
    }
}

/// FRI interface states (intf.state).
pub mod fri_state {
    pub const OFF: u64 = 0;
    pub const MONITOR: u64 = 1;
    pub const COMMAND: u64 = 2;
    /// FRI_STATE_INVALID (-1 in friComm.h).
    pub const INVALID: u64 = 0xFFFF;
}

/// Bits of [`RobotState::remote_flags`]: what fri-bridge found in the measurement and what
/// it does with it.
pub mod remote_flags {
    /// The low byte: the groups of optional fields that came non-finite (teleimp_fri's
    /// `optional` bits: KRL reals 1, interface timing 2, temperature 4, Cartesian frames 8,
    /// estimated TCP wrench 16, Jacobian 32, mass matrix 64, gravity 128). They are 0 in
    /// this sample.
    pub const NONFINITE_OPTIONAL: u64 = 0xFF;
    /// Not every drive is powered: the answer mirrors the robot.
    pub const DRIVES_OFF: u64 = 1 << 8;
    /// robot.control is not the mode the bridge asked for: the answer mirrors.
    pub const MODE_MISMATCH: u64 = 1 << 9;
    /// The bridge is disengaged (it mirrors until `teleimp engage`).
    pub const DISENGAGED: u64 = 1 << 10;
    /// intf.state or intf.quality is FRI's INVALID.
    pub const INVALID: u64 = 1 << 11;
    /// Any of these keeps the solvers idle, as monitor mode does: on its end they anchor
    /// anew where the robot is.
    pub const HOLDS_SOLVERS: u64 = DRIVES_OFF | MODE_MISMATCH | DISENGAGED | INVALID;
}

/// FRI robot control modes (robot.control).
pub mod control_mode {
    pub const OTHER: u64 = 0;
    pub const POSITION: u64 = 1;
    pub const CART_IMP: u64 = 2;
    pub const JNT_IMP: u64 = 3;
}

described! {
/// The robot as measured, one per FRI measurement, published by fri-bridge.
///
/// The Cartesian quantities are converted from FRI's conventions to teleimp's: wrench and
/// Jacobian rows are ordered (x, y, z, rx, ry, rz), poses are 4x4.
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::RobotState")]
pub struct RobotState {
    pub header: Header,
    /// sendSeqCount of the measurement datagram.
    pub fri_seq: u64,
    /// [`fri_state`].
    pub fri_state: u64,
    /// FRI quality: 0 UNACCEPTABLE, 1 BAD, 2 OK, 3 PERFECT.
    pub fri_quality: u64,
    /// [`control_mode`].
    pub control_mode: u64,
    /// Drive power bitfield.
    pub power: u64,
    /// The robot's timestamp, s.
    pub fri_time: f64,
    /// Measured joint positions, rad.
    pub q: [f64; N_JOINTS],
    /// The last commanded joint positions: as the robot reports them (cmdJntPos + FRI
    /// offset), or, when fri-bridge answers with the previous tick's targets, the command
    /// it has just sent for this measurement (the solvers step from it).
    pub q_cmd: [f64; N_JOINTS],
    /// Measured joint torques, Nm.
    pub tau: [f64; N_JOINTS],
    /// Estimated external joint torques, Nm.
    pub tau_ext: [f64; N_JOINTS],
    /// Estimated external wrench at the TCP (fx fy fz tx ty tz).
    pub ext_wrench: [f64; 6],
    /// Measured flange pose, 4x4 row-major.
    pub pose: [f64; 16],
    /// 6x7 geometric Jacobian, rows vx vy vz wx wy wz.
    pub jacobian: [f64; 6 * N_JOINTS],
    /// 7x7 joint-space mass matrix.
    pub mass_matrix: [f64; N_JOINTS * N_JOINTS],
    /// Gravity torque, Nm.
    pub gravity: [f64; N_JOINTS],
    /// The robot's statistics: answer rate, latency, jitter, miss rate.
    pub fri_stats: [f64; 4],
    /// The robot's miss counter.
    pub fri_miss_counter: u64,
    /// Bits of [`remote_flags`].
    pub remote_flags: u64,
    /// The bridge's engagement, 0 (it mirrors) to 1 (the solvers' targets), ramped by
    /// `teleimp engage` / `teleimp disengage`.
    pub engaged: f64,
}
}

impl RobotState {
    /// Whether the solvers step for this state: the robot in command mode and nothing of
    /// [`remote_flags::HOLDS_SOLVERS`] (else they are idle, as in monitor mode).
    pub fn solvers_run(&self) -> bool {
        self.fri_state == fri_state::COMMAND && self.remote_flags & remote_flags::HOLDS_SOLVERS == 0
    }
}

impl Default for RobotState {
    fn default() -> Self {
        Zeroable::zeroed()
    }
}

described! {
/// Which inputs a solver used for one robot/state: each identified by its sample's seq and
/// stamp_ns (a stamp of 0: none came since the last state), so that a recording of the
/// session feeds the same inputs through the same code again (`teleimp rerun`).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::InputsUsed")]
pub struct InputsUsed {
    /// The robot/state stepped from (its stamp is its origin).
    pub state_seq: u64,
    pub state_stamp_ns: u64,
    /// The sensors/mocap frames fed since the last state, and the newest of them.
    pub mocap_frames: u64,
    pub mocap_seq: u64,
    pub mocap_stamp_ns: u64,
    /// The estimator/stiffness sample read (cms-cds-solver).
    pub estimate_seq: u64,
    pub estimate_stamp_ns: u64,
    /// The robot/command read for the share of q_c (cms-cds-solver).
    pub command_seq: u64,
    pub command_stamp_ns: u64,
}
}

described! {
/// A robot/state a solver handled without a target (the solvers do not run, or it was
/// skipped), with the inputs it read: with the targets, every state a solver handled, in
/// the order it handled them.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::SolverIdle")]
pub struct SolverIdle {
    /// origin_ns is the state's.
    pub header: Header,
    /// CLOCK_MONOTONIC ns when the solver was woken for it.
    pub woken_ns: u64,
    /// [`solver_outcome`]: why there is no target.
    pub outcome: u64,
    pub inputs: InputsUsed,
}
}

/// Why a solver gave no target for a robot/state ([`SolverIdle::outcome`]).
pub mod solver_outcome {
    /// The solvers do not run (`RobotState::solvers_run` is false).
    pub const IDLE: u64 = 0;
    /// Out of limits, not engaged, or no step.
    pub const SKIPPED: u64 = 1;
}

described! {
/// A solver's candidate next joint command for one tick.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::JointTarget")]
pub struct JointTarget {
    /// origin_ns is the RobotState's stamp this target was computed for.
    pub header: Header,
    pub q: [f64; N_JOINTS],
    pub qdot: [f64; N_JOINTS],
    /// The solver's cost (C_g for min-effort, eq. 3).
    pub cost: f64,
    /// Time the solver spent on this step, ns.
    pub compute_ns: u64,
    /// Common-mode stiffness k_cms (CMS-CDS only, else 0).
    pub k_cms: f64,
    /// Joint stiffness K_c = k_cms K_s, Nm/rad (CMS-CDS only, else 0).
    pub joint_stiffness: [f64; N_JOINTS],
    /// Stiffness error norm |e_s| (CMS-CDS only, else 0).
    pub stiffness_error: f64,
    /// CLOCK_MONOTONIC ns when the solver was woken for this tick's robot/state (the
    /// computation ends at `header.stamp_ns`, just before the target is published).
    pub woken_ns: u64,
    /// The inputs this target was computed from.
    pub inputs: InputsUsed,
}
}

described! {
/// The command as sent to the robot.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::JointCommand")]
pub struct JointCommand {
    pub header: Header,
    /// reflSeqCount of the answer (= the measurement's sendSeqCount).
    pub fri_seq: u64,
    /// FRI cmdFlags.
    pub flags: u64,
    /// [`control_mode`] the command is meant for.
    pub mode: u64,
    pub q: [f64; N_JOINTS],
    pub stiffness: [f64; N_JOINTS],
    pub damping: [f64; N_JOINTS],
    pub add_torque: [f64; N_JOINTS],
    /// Soft-switch blend factor (eq. 17).
    pub xi: f64,
    /// Bits of [`command_flags`]: what the safety check changed.
    pub safety: u64,
    /// The share of cms-cds-solver's q_c in `q`: xi when both solvers' targets came, 1
    /// with q_c alone, 0 without it (cms-cds-solver fits k_cms to the self-motion the
    /// robot executes).
    pub q_c_share: f64,
    /// What this answer used besides its measurement (robot/fri_received of the same
    /// origin).
    pub inputs: CommandInputs,
}
}

described! {
/// What one answer of fri-bridge used besides its measurement, each sample by its stamp_ns
/// (0: none): the targets it took, and what it read after the answer before (the F/T
/// sample, the estimate, a request of the supervisor), so that a recording re-runs the
/// bridge's answers (`teleimp rerun`).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::CommandInputs")]
pub struct CommandInputs {
    pub min_effort_stamp_ns: u64,
    pub cms_cds_stamp_ns: u64,
    pub ft_stamp_ns: u64,
    /// 1 if an F/T process published (else the robot's force is used).
    pub ft_publishing: u64,
    pub estimate_stamp_ns: u64,
    /// The bridge/control request read (`teleimp engage` / `disengage`).
    pub request_stamp_ns: u64,
    /// Which solvers published: bit 0 min-effort, bit 1 CMS-CDS.
    pub running: u64,
}
}

/// Words of [`FriReceived::datagram`]: an FRI v1 measurement (916 bytes) fits.
pub const FRI_DATAGRAM_WORDS: usize = 115;

described! {
/// An FRI measurement fri-bridge answered, in its wire format (re-encoded from what was
/// decoded, which is exact), published after the answer is sent: with robot/command's
/// inputs, a recording re-runs every answer (`teleimp rerun`).
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::FriReceived")]
pub struct FriReceived {
    /// stamp_ns = origin_ns = the read (robot/state's and robot/command's origin).
    pub header: Header,
    /// The datagram's arrival in the kernel, CLOCK_MONOTONIC ns.
    pub kernel_ns: u64,
    /// Bytes of the datagram in `datagram` (little-endian, the rest 0).
    pub len: u64,
    pub datagram: [u64; FRI_DATAGRAM_WORDS],
}
}

impl Default for FriReceived {
    fn default() -> Self {
        Zeroable::zeroed()
    }
}

impl FriReceived {
    /// The datagram's bytes (at most its buffer).
    pub fn bytes(&self) -> &[u8] {
        let all: &[u8] = bytemuck::cast_slice(&self.datagram);
        &all[..(self.len as usize).min(all.len())]
    }

    /// Stores `bytes` (cut at the buffer's size).
    pub fn set_bytes(&mut self, bytes: &[u8]) {
        let all: &mut [u8] = bytemuck::cast_slice_mut(&mut self.datagram);
        let n = bytes.len().min(all.len());
        all[..n].copy_from_slice(&bytes[..n]);
        all[n..].fill(0);
        self.len = n as u64;
    }
}

/// Bits of [`JointCommand::safety`] and [`LoopTrace::flags`].
pub mod command_flags {
    /// A non-finite value was replaced by the last command.
    pub const NON_FINITE: u64 = 1;
    /// A position was clamped to the joint limits.
    pub const POSITION_CLAMPED: u64 = 2;
    /// A step was limited to the joint velocity limits.
    pub const VELOCITY_CLAMPED: u64 = 4;
    /// The min-effort solver missed this tick's deadline.
    pub const MISSED_MIN_EFFORT: u64 = 8;
    /// The CMS-CDS solver missed this tick's deadline.
    pub const MISSED_CMS_CDS: u64 = 16;
    /// The command mirrors the robot (cmdJntPos + cmdJntPosFriOffset): in monitor mode, or
    /// for one of the reasons below.
    pub const MIRRORED: u64 = 32;
    /// trace/loop only: the answer used the targets computed from the previous tick's
    /// robot/state (fri-bridge `targets = "previous-tick"`); the trace's state_published_ns
    /// and solver stamps are that state's.
    pub const TARGETS_OF_PREVIOUS_TICK: u64 = 64;
    /// Mirrored in command mode: a drive was unpowered.
    pub const DRIVES_OFF: u64 = 128;
    /// Mirrored in command mode: robot.control was not the mode asked for.
    pub const MODE_MISMATCH: u64 = 256;
    /// Mirrored in command mode: the bridge was disengaged.
    pub const DISENGAGED: u64 = 512;
}

described! {
/// Per-tick timestamps of the robot loop, published by fri-bridge after the answer was
/// sent. Each hop of a tick is the difference of two stamps (all CLOCK_MONOTONIC ns; 0 where
/// the event did not happen this tick).
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::LoopTrace")]
pub struct LoopTrace {
    /// origin_ns = receive time of the measurement.
    pub header: Header,
    pub fri_seq: u64,
    /// Measurement datagram returned from recv.
    pub recv_ns: u64,
    /// robot/state published.
    pub state_published_ns: u64,
    /// Solver targets available, or the deadline budget ran out.
    pub targets_ns: u64,
    /// Answer datagram handed to the kernel.
    pub sent_ns: u64,
    /// sent_ns - recv_ns.
    pub latency_ns: u64,
    /// Bits of [`command_flags`].
    pub flags: u64,
    /// Total deadline misses of the bridge so far (any solver).
    pub deadline_misses: u64,
    /// The measurement datagram's arrival in the kernel (SO_TIMESTAMPNS): recv_ns minus
    /// this is the bridge's wake-up.
    pub kernel_rx_ns: u64,
    /// Per solver (min-effort, cms-cds): woken for this tick's robot/state.
    pub solver_woken_ns: [u64; 2],
    /// Per solver: its target computed (just before it was published).
    pub solver_done_ns: [u64; 2],
    /// Per solver: this tick's target read by the bridge.
    pub target_rx_ns: [u64; 2],
    /// Answer ready, just before it was handed to the kernel.
    pub answer_ready_ns: u64,
    /// Older measurements found queued behind this one and not answered (the bridge
    /// answers the newest after a stall), total so far.
    pub stale_skipped: u64,
}
}

described! {
/// robot-sim's own view of one FRI cycle, published by robot-sim after the cycle closed
/// (no wake-up: readers poll). Counters are totals since robot-sim started, so a window is
/// the difference of its first and last sample.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::RobotTrace")]
pub struct RobotTrace {
    /// stamp_ns = origin_ns = send_ns.
    pub header: Header,
    /// sendSeqCount of the cycle's measurement.
    pub fri_seq: u64,
    /// When the measurement was due on robot-sim's 1 kHz schedule.
    pub due_ns: u64,
    /// Measurement handed to the kernel.
    pub send_ns: u64,
    /// Kernel arrival (SO_TIMESTAMPNS) of the answer that closed the cycle in time, else 0.
    pub answer_ns: u64,
    /// answer_ns - send_ns: the round trip as the robot sees it, else 0.
    pub round_trip_ns: u64,
    /// Bits of [`robot_trace_flags`].
    pub flags: u64,
    /// FRI state and quality after the cycle.
    pub fri_state: u64,
    pub fri_quality: u64,
    /// Totals: answers arrived after their cycle closed; cycles that closed without an
    /// answer and none came later; robot-sim's own overruns (its wake-up for a cycle later
    /// than `overrun threshold`, its host stalling: not charged to the remote); drops from
    /// command to monitor mode; quality changes.
    pub late: u64,
    pub missing: u64,
    pub overruns: u64,
    pub drops_to_monitor: u64,
    pub quality_changes: u64,
    /// Total cycles (measurements sent).
    pub cycles: u64,
    /// The measurement's robot.power (0x7F: every drive powered).
    pub power: u64,
    /// The joint stiffness the controller applies after the cycle, Nm/rad (0 outside
    /// joint impedance): what a command's JNTSTIFF set, else what the KRL program set.
    pub joint_stiffness: [f64; N_JOINTS],
}
}

described! {
/// One link's clock message to the other site (`teleimp link`, 10 Hz on link/clock, which
/// crosses the link both ways): its send time, and the newest message it received from the
/// other site with when it arrived. From the two, the receiver gets one round trip and the
/// offset between the two hosts' clocks (the NTP exchange: t1 sent here, t2 received there,
/// t3 sent there, t4 received here).
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::LinkClock")]
pub struct LinkClock {
    /// stamp_ns = origin_ns = the send time (t3 for the receiver), sender's clock.
    pub header: Header,
    /// A number the sending link drew when it started: a link ignores its own messages.
    pub sender: u64,
    /// The sender of the newest message received from the other site (0: none yet).
    pub echo_sender: u64,
    /// That message's send time, the other site's clock (t1 for the receiver).
    pub echo_sent_ns: u64,
    /// Its arrival, the sender's clock (t2 for the receiver).
    pub echo_received_ns: u64,
    /// The sender's own estimate: the other site's clock minus its own, ns (0 until
    /// synchronised).
    pub offset_ns: i64,
    /// The round trip of that estimate, ns (0 until synchronised).
    pub round_trip_ns: u64,
}
}

described! {
/// A sample that crossed the link, as the receiving site's link saw it arrive
/// (link/arrivals, one per sample of every service the link imports).
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::LinkArrival")]
pub struct LinkArrival {
    /// stamp_ns = the arrival, this host's clock; origin_ns = the sample's origin_ns moved
    /// to this host's clock (0 until the clocks are synchronised).
    pub header: Header,
    /// Index of the sample's service in `services::ALL`.
    pub service: u64,
    /// The sample's own header, as sent (the other site's clock).
    pub sample_seq: u64,
    pub sample_stamp_ns: u64,
    pub sample_origin_ns: u64,
    /// The other site's clock minus this one's when it arrived, ns, and the round trip
    /// that estimate came from (0 and 0: not synchronised yet).
    pub offset_ns: i64,
    pub round_trip_ns: u64,
}
}

/// Bits of [`RobotTrace::flags`].
pub mod robot_trace_flags {
    /// The answer arrived within the cycle.
    pub const ANSWERED: u64 = 1;
    /// The cycle closed without an answer in time.
    pub const MISSED: u64 = 2;
    /// robot-sim sent this measurement late (its own overrun).
    pub const OVERRUN: u64 = 4;
    /// Command mode was entered after this cycle.
    pub const ENTERED_COMMAND: u64 = 8;
    /// The robot dropped from command to monitor mode after this cycle.
    pub const DROPPED_TO_MONITOR: u64 = 16;
    /// FRI quality changed after this cycle.
    pub const QUALITY_CHANGED: u64 = 32;
}

/// Process states in [`Heartbeat::state`].
pub mod process_state {
    pub const STARTING: u64 = 0;
    pub const RUNNING: u64 = 1;
    pub const STOPPING: u64 = 2;
    pub const STANDBY: u64 = 3;

    pub fn name(state: u64) -> &'static str {
        match state {
            STARTING => "starting",
            RUNNING => "running",
            STOPPING => "stopping",
            STANDBY => "standby",
            _ => "unknown",
        }
    }
}

/// Declares the typed heartbeat counters of one kind of process: a struct of named `u64`
/// fields, carried in [`Heartbeat::counters`] in declaration order with
/// [`Heartbeat::kind`] = `KIND`, so that `teleimp status` and the tests read them by name.
macro_rules! heartbeat_counters {
    ($(
        $(#[$meta:meta])*
        $name:ident = $kind:literal {
            $( $(#[$fmeta:meta])* $field:ident, )*
        }
    )*) => {
        $(
            $(#[$meta])*
            #[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
            pub struct $name {
                $( $(#[$fmeta])* pub $field: u64, )*
            }

            impl $name {
                /// The field names, in wire order.
                pub const NAMES: &'static [&'static str] = &[$(stringify!($field)),*];
            }

            const _: () = assert!($name::NAMES.len() <= HEARTBEAT_COUNTERS);

            impl HeartbeatCounters for $name {
                const KIND: u64 = $kind;

                fn to_array(&self) -> [u64; HEARTBEAT_COUNTERS] {
                    let values = [$(self.$field),*];
                    let mut a = [0; HEARTBEAT_COUNTERS];
                    a[..values.len()].copy_from_slice(&values);
                    a
                }

                fn from_array(a: &[u64; HEARTBEAT_COUNTERS]) -> Self {
                    let mut it = a.iter().copied();
                    Self { $( $field: it.next().unwrap_or(0), )* }
                }
            }
        )*

        /// The counter names of a heartbeat of `kind` (empty for an unknown kind).
        pub fn counter_names(kind: u64) -> &'static [&'static str] {
            match kind {
                $( $kind => $name::NAMES, )*
                _ => &[],
            }
        }
    };
}

/// Typed counters carried by a heartbeat.
pub trait HeartbeatCounters: Copy + Default {
    const KIND: u64;
    fn to_array(&self) -> [u64; HEARTBEAT_COUNTERS];
    fn from_array(a: &[u64; HEARTBEAT_COUNTERS]) -> Self;
}

/// A heartbeat without counters (tools, helpers).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct NoCounters;

impl HeartbeatCounters for NoCounters {
    const KIND: u64 = 0;
    fn to_array(&self) -> [u64; HEARTBEAT_COUNTERS] {
        [0; HEARTBEAT_COUNTERS]
    }
    fn from_array(_: &[u64; HEARTBEAT_COUNTERS]) -> Self {
        NoCounters
    }
}

heartbeat_counters! {
    /// robot-sim's counters.
    RobotSimCounters = 1 {
        measurements,
        answers_ok,
        late,
        missing,
        bad_answers,
        fri_state,
        fri_quality,
        limit_stops,
        /// FRI control mode code (robot.control).
        control_mode,
        mode_refusals,
        /// Simulation steps whose state became non-finite (reset and stopped).
        sim_faults,
        /// Net F/T RDT records sent by the simulated wrist sensor.
        netft_records,
        /// RDT requests served (start, stop, bias, latch reset).
        netft_requests,
        /// RDT datagrams refused: malformed, unknown or unsupported commands.
        netft_bad_requests,
        /// robot-sim's own overruns (see [`crate::RobotTrace`]).
        overruns,
        /// Drops from command to monitor mode.
        drops_to_monitor,
        /// FRI datagrams from anyone but the configured remote: ignored.
        fri_foreign,
        /// RDT datagrams from anyone but the configured Net F/T client: ignored.
        netft_foreign,
        /// Cycles with a drive unpowered (robot-sim's `[drives]` phases).
        drives_off_cycles,
        /// Commands in command mode with the drives off that did not mirror.
        unmirrored_while_off,
        /// Times the drives came back, and the largest distance from the arm to the
        /// set-point it then moved to (µrad on a joint, µm in Cartesian impedance).
        power_returns,
        power_return_step_micro,
        /// 1 while the remote holds the KRL program in monitor mode (intData[2] = 1).
        fri_held,
    }

    /// fri-bridge's counters.
    FriBridgeCounters = 2 {
        answered,
        bad_datagrams,
        /// Answers without the target of a running solver.
        deadline_misses,
        /// Commands the safety layer changed.
        safety_interventions,
        fri_state,
        send_errors,
        /// Queued older measurements not answered (the newest was).
        stale_skipped,
        /// Datagrams from anyone but the configured robot: not read, not answered.
        foreign,
        /// Measurements answered with the mirror because a drive was unpowered.
        drives_off,
        /// Measurements in command mode with robot.control not the mode asked for: mirrored.
        mode_mismatches,
        /// Measurements with a non-finite optional field (answered all the same).
        nonfinite_optional,
        /// Measurements with FRI's INVALID state or quality.
        invalid_state,
        /// The engagement now, per mille (0 mirrors, 1000 the solvers' targets).
        engaged_permille,
        /// Engage and disengage requests taken.
        engage_requests,
    }

    /// The acquisition processes' counters (emg- and mocap-acquisition).
    AcquisitionCounters = 3 {
        /// Samples published.
        samples,
        /// Samples published more than a period after they were due.
        late,
        /// Samples missing from the stream: skipped after a stall, lost by the sensor (a
        /// sequence gap) or interpolated across missing rows of a replayed file.
        gaps,
        /// Datagrams or records refused (malformed, from a foreign address).
        bad,
        /// Periods in which the sensor delivered nothing new (nothing published).
        stale,
        /// Times a replayed file started over (--loop).
        loops,
    }

    /// ft-acquisition's counters: the acquisition counters, then the Net F/T source's.
    FtCounters = 4 {
        samples,
        late,
        gaps,
        bad,
        stale,
        loops,
        /// Source records used (Net F/T RDT records; several per 200 Hz period).
        records,
        /// Duplicate or out-of-order records, dropped.
        reordered,
        /// Records whose status word was not 0 (used, and counted).
        flagged,
        /// Start requests re-sent because the sensor fell silent.
        restarts,
    }

    /// stiffness-estimator's counters.
    EstimatorCounters = 5 {
        /// EMG samples processed.
        samples,
        /// Estimates published.
        estimates,
        /// EMG sequence numbers skipped (samples lost before the estimator saw them).
        gaps,
        /// seq of the newest estimate computed (published or not).
        last_seq,
        /// The publishing window on estimator/stiffness (see `EstimatorCommand`).
        publish_from,
        publish_until,
        /// Estimates published on estimator/standby instead.
        standby_estimates,
        /// Commands that arrived after their boundary had passed (the handover came too late).
        late_commands,
        /// Times sensors/emg started over (a restarted or looping source).
        source_restarts,
        /// Estimates held back at the start of a window until the previous instance's last
        /// one was out on estimator/stiffness (teleimp_handover::Gate).
        held_back,
        /// Hold-backs ended because the previous instance did not come in time.
        hold_timeouts,
        /// Estimates not published because another instance had already published that
        /// seq or a later one.
        superseded,
    }

    /// The solvers' counters.
    SolverCounters = 6 {
        /// Targets published.
        steps,
        /// States skipped (non-finite or out-of-limit q_cmd, or a singular step).
        skipped,
        /// Compute time of the last step and the worst so far, ns.
        compute_ns_last,
        compute_ns_max,
        /// Steps with CDS frozen near a singularity (cms-cds-solver).
        frozen,
        /// 1 while the flange is held where it was because no sensors/mocap sample came
        /// for `reference.hold_after_ms` (the operator's site is silent: link lost, mocap
        /// stopped); how many holds began; ticks held in all.
        holding,
        holds,
        held_ticks,
        /// cms-cds-solver: 1 while K_h is the configured safe stiffness because no
        /// estimator/stiffness sample came for `hold_after_ms`; how many such holds began.
        stiffness_holding,
        stiffness_holds,
        /// cms-cds-solver's per-joint variant: ||K_h - K_real||_F / ||K_h||_F of the last
        /// step, in thousandths (0 for the other variants and min-effort-solver).
        realised_error_permille,
    }

    /// The recorder's counters (`teleimp record`).
    RecorderCounters = 7 {
        /// Messages handed to the writer thread.
        received,
        /// Messages written to the file(s).
        written,
        /// Samples missing from a publisher's sequence (lost before the recorder read them).
        seq_gaps,
        /// Messages dropped because the writer thread fell behind.
        dropped,
        /// Services subscribed to.
        services,
        /// Bytes written, all files.
        bytes,
        /// Files started (1 + rotations).
        files,
        /// Flushes (chunk closed, data handed to the OS).
        flushes,
    }

    /// `teleimp replay`'s counters.
    ReplayCounters = 8 {
        /// Messages published.
        published,
        /// Passes through the file (more than one with --loop).
        passes,
    }

    /// The supervisor's counters (`teleimp up`).
    SupervisorCounters = 9 {
        /// Processes running, and not running.
        running,
        not_running,
        /// Restarts so far, all processes.
        restarts,
    }

    /// mocap-acquisition's counters: the acquisition counters, then the NatNet source's.
    MocapCounters = 10 {
        samples,
        late,
        gaps,
        bad,
        stale,
        loops,
        /// NatNet frames of data received.
        records,
        /// Duplicate or out-of-order frames (by frame number), dropped.
        reordered,
        /// Frames in which the wrist's rigid body was not tracked (or not yet known from
        /// the model definitions): not published.
        dropouts,
        /// Frames published with the elbow or the shoulder marker untracked.
        partial,
        /// Connection requests re-sent because the server fell silent, and streams whose
        /// frame numbers started over (Motive restarted).
        restarts,
    }

    /// `teleimp viz`'s counters.
    VizCounters = 12 {
        /// Samples taken from the graph's services.
        received,
        /// Samples forwarded to the WebSocket clients (after decimation).
        forwarded,
        /// Clients connected now.
        clients,
        /// Scene updates (frames, ellipsoids, force arrow) sent.
        scenes,
    }

    /// `teleimp link`'s counters.
    LinkCounters = 13 {
        /// 1 while the tunnel bridges services with the other site.
        bridged,
        /// Samples of this site's services seen published (each crosses the link).
        exported,
        /// Samples of the other site's services that arrived here.
        imported,
        /// Samples missing from an arrived publisher's sequence, and arrivals older than
        /// their predecessor.
        gaps,
        reordered,
        /// Clock messages sent and received.
        clock_sent,
        clock_received,
        /// 1 while the clocks are synchronised (a round trip in the last 5 s).
        synchronised,
        /// The best round trip of the current estimate, us; the other site's clock minus
        /// this one's, us, as two counters (one of them 0) since counters are unsigned.
        round_trip_us,
        offset_ahead_us,
        offset_behind_us,
        /// Wake-ups of the link's loop.
        wakes,
    }

    /// emg-acquisition's counters: the acquisition counters, then the LSL source's.
    EmgCounters = 11 {
        samples,
        late,
        gaps,
        bad,
        stale,
        loops,
        /// LSL chunks pulled.
        records,
        /// Samples whose LSL timestamp was not after the previous one's, dropped.
        reordered,
        /// Chunks that arrived more than 50 ms after their newest sample was taken (the
        /// LSL timestamp mapped to this host's clock).
        late_chunks,
    }
}

described! {
/// Sent at 10 Hz by every process on `system/heartbeat`.
#[derive(Debug, Default, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[repr(C)]
#[type_name("teleimp::Heartbeat")]
pub struct Heartbeat {
    pub header: Header,
    /// Process name, UTF-8, zero padded (see [`Heartbeat::name`]).
    pub name: [u64; 4],
    pub pid: u64,
    /// [`process_state`].
    pub state: u64,
    /// Instance id (distinguishes two instances of the same process).
    pub instance: u64,
    /// Time since the process started, ns.
    pub uptime_ns: u64,
    /// Main-loop iterations so far.
    pub ticks: u64,
    /// Main-loop rate over the last heartbeat period, Hz.
    pub rate_hz: f64,
    /// Process-specific counters, of the layout [`Heartbeat::kind`] names (see
    /// [`Heartbeat::counters_as`] and [`counter_names`]).
    pub counters: [u64; HEARTBEAT_COUNTERS],
    /// Which [`HeartbeatCounters`] `counters` holds (0: none).
    pub kind: u64,
}
}

impl Heartbeat {
    /// Name length limit in bytes.
    pub const NAME_LEN: usize = 32;

    /// The counters as `C`, whatever kind the heartbeat says (the caller knows which
    /// process it reads; [`Heartbeat::kind`] tells a reader that does not).
    pub fn counters_as<C: HeartbeatCounters>(&self) -> C {
        C::from_array(&self.counters)
    }

    /// The counters by name: (name, value) of the heartbeat's kind.
    pub fn named_counters(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        counter_names(self.kind)
            .iter()
            .zip(self.counters)
            .map(|(n, v)| (*n, v))
    }

    /// Stores `name`, cut at [`Self::NAME_LEN`] bytes on a character boundary.
    pub fn set_name(&mut self, name: &str) {
        control::put_text(&mut self.name, name);
    }

    /// The stored name; invalid UTF-8 (from a foreign publisher) is replaced.
    pub fn name(&self) -> String {
        control::text(&self.name)
    }
}

samples!(
    EmgSample,
    Wrench,
    MocapFrame,
    StiffnessEstimate,
    RobotState,
    JointTarget,
    SolverIdle,
    JointCommand,
    FriReceived,
    LoopTrace,
    RobotTrace,
    Heartbeat,
    EstimatorCommand,
    BridgeCommand,
    LinkClock,
    LinkArrival,
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeat_name_round_trips_and_truncates() {
        let mut h = Heartbeat::default();
        h.set_name("fri-bridge");
        assert_eq!(h.name(), "fri-bridge");
        h.set_name(&"x".repeat(40));
        assert_eq!(h.name().len(), 32);
        h.set_name("ä".repeat(20).as_str());
        assert_eq!(h.name(), "ä".repeat(16));
    }
}

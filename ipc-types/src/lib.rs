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
pub mod limits;
pub mod schema;
pub mod services;

pub use clock::monotonic_ns;
pub use control::EstimatorCommand;

/// Number of robot joints (KUKA LWR 4+).
pub const N_JOINTS: usize = 7;
/// Number of EMG channels.
pub const N_EMG: usize = 8;
/// Number of process-specific counters in a heartbeat.
pub const HEARTBEAT_COUNTERS: usize = 16;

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
}
}

impl Default for RobotState {
    fn default() -> Self {
        Zeroable::zeroed()
    }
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
    /// The robot was in monitor mode: the command mirrors it.
    pub const MIRRORED: u64 = 32;
    /// trace/loop only: the answer used the targets computed from the previous tick's
    /// robot/state (fri-bridge `targets = "previous-tick"`); the trace's state_published_ns
    /// and solver stamps are that state's.
    pub const TARGETS_OF_PREVIOUS_TICK: u64 = 64;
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

/// Meaning of [`Heartbeat::counters`] for robot-sim.
pub mod robot_sim_counters {
    pub const MEASUREMENTS: usize = 0;
    pub const ANSWERS_OK: usize = 1;
    pub const LATE: usize = 2;
    pub const MISSING: usize = 3;
    pub const BAD_ANSWERS: usize = 4;
    pub const FRI_STATE: usize = 5;
    pub const FRI_QUALITY: usize = 6;
    pub const LIMIT_STOPS: usize = 7;
    /// FRI control mode code (robot.control).
    pub const CONTROL_MODE: usize = 8;
    pub const MODE_REFUSALS: usize = 9;
    /// Simulation steps whose state became non-finite (reset and stopped).
    pub const SIM_FAULTS: usize = 10;
    /// Net F/T RDT records sent by the simulated wrist sensor.
    pub const NETFT_RECORDS: usize = 11;
    /// RDT requests served (start, stop, bias, latch reset).
    pub const NETFT_REQUESTS: usize = 12;
    /// RDT datagrams refused: malformed, unknown or unsupported commands.
    pub const NETFT_BAD_REQUESTS: usize = 13;
    /// robot-sim's own overruns (see [`crate::RobotTrace`]).
    pub const OVERRUNS: usize = 14;
    /// Drops from command to monitor mode.
    pub const DROPS_TO_MONITOR: usize = 15;
}

/// Meaning of [`Heartbeat::counters`] for fri-bridge.
pub mod fri_bridge_counters {
    pub const ANSWERED: usize = 0;
    pub const BAD_DATAGRAMS: usize = 1;
    pub const DEADLINE_MISSES: usize = 2;
    pub const SAFETY_INTERVENTIONS: usize = 3;
    pub const FRI_STATE: usize = 4;
    pub const SEND_ERRORS: usize = 5;
    /// Queued older measurements not answered (the newest was).
    pub const STALE_SKIPPED: usize = 6;
}

/// Meaning of [`Heartbeat::counters`] for the acquisition processes (emg-, mocap- and
/// ft-acquisition).
pub mod acquisition_counters {
    /// Samples published.
    pub const SAMPLES: usize = 0;
    /// Samples published more than a period after they were due.
    pub const LATE: usize = 1;
    /// Samples missing from the stream: skipped after a stall, lost by the sensor (a
    /// sequence gap) or interpolated across missing rows of a replayed file.
    pub const GAPS: usize = 2;
    /// Datagrams or records refused (malformed, from a foreign address).
    pub const BAD: usize = 3;
    /// Periods in which the sensor delivered nothing new (nothing published).
    pub const STALE: usize = 4;
    /// Times a replayed file started over (--loop).
    pub const LOOPS: usize = 5;
}

/// Meaning of [`Heartbeat::counters`] for stiffness-estimator.
pub mod estimator_counters {
    /// EMG samples processed.
    pub const SAMPLES: usize = 0;
    /// Estimates published.
    pub const ESTIMATES: usize = 1;
    /// EMG sequence numbers skipped (samples lost before the estimator saw them).
    pub const GAPS: usize = 2;
    /// seq of the newest estimate computed (published or not).
    pub const LAST_SEQ: usize = 3;
    /// The publishing window on estimator/stiffness (see `EstimatorCommand`).
    pub const PUBLISH_FROM: usize = 4;
    pub const PUBLISH_UNTIL: usize = 5;
    /// Estimates published on estimator/standby instead.
    pub const STANDBY_ESTIMATES: usize = 6;
    /// Commands that arrived after their boundary had passed (the handover came too late).
    pub const LATE_COMMANDS: usize = 7;
    /// Times sensors/emg started over (a restarted or looping source).
    pub const SOURCE_RESTARTS: usize = 8;
}

/// Meaning of [`Heartbeat::counters`] for the solvers.
pub mod solver_counters {
    /// Targets published.
    pub const STEPS: usize = 0;
    /// States skipped (non-finite or out-of-limit q_cmd, or a singular step).
    pub const SKIPPED: usize = 1;
    /// Compute time of the last step and the worst so far, ns.
    pub const COMPUTE_NS_LAST: usize = 2;
    pub const COMPUTE_NS_MAX: usize = 3;
    /// Steps with CDS frozen near a singularity (cms-cds-solver).
    pub const FROZEN: usize = 4;
}

/// Meaning of [`Heartbeat::counters`] for the recorder (`teleimp record`).
pub mod recorder_counters {
    /// Messages handed to the writer thread.
    pub const RECEIVED: usize = 0;
    /// Messages written to the file(s).
    pub const WRITTEN: usize = 1;
    /// Samples missing from a publisher's sequence (lost before the recorder read them).
    pub const SEQ_GAPS: usize = 2;
    /// Messages dropped because the writer thread fell behind.
    pub const DROPPED: usize = 3;
    /// Services subscribed to.
    pub const SERVICES: usize = 4;
    /// Bytes written, all files.
    pub const BYTES: usize = 5;
    /// Files started (1 + rotations).
    pub const FILES: usize = 6;
    /// Flushes (chunk closed, data handed to the OS).
    pub const FLUSHES: usize = 7;
}

/// Meaning of [`Heartbeat::counters`] for `teleimp replay`.
pub mod replay_counters {
    /// Messages published.
    pub const PUBLISHED: usize = 0;
    /// Passes through the file (more than one with --loop).
    pub const PASSES: usize = 1;
}

/// Meaning of [`Heartbeat::counters`] for ft-acquisition: the acquisition counters, then
/// the Net F/T source's own.
pub mod ft_counters {
    pub use super::acquisition_counters::*;
    /// Source records used (Net F/T RDT records; several per 200 Hz period).
    pub const RECORDS: usize = 6;
    /// Duplicate or out-of-order records, dropped.
    pub const REORDERED: usize = 7;
    /// Records whose status word was not 0 (used, and counted).
    pub const FLAGGED: usize = 8;
    /// Start requests re-sent because the sensor fell silent.
    pub const RESTARTS: usize = 9;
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
    /// Process-specific counters (see the `*_counters` modules).
    pub counters: [u64; HEARTBEAT_COUNTERS],
}
}

impl Heartbeat {
    /// Name length limit in bytes.
    pub const NAME_LEN: usize = 32;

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
    JointCommand,
    LoopTrace,
    RobotTrace,
    Heartbeat,
    EstimatorCommand,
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

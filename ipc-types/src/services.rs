//! Every service of the graph: its name, sample rate and the quality of service it is
//! created with.
//!
//! iceoryx2 fixes a service's QoS when the first process creates it and refuses later
//! openers that ask for more, so all processes take these settings from here and only here.
//! Each service also names its sample type, so tools that walk the whole graph (the
//! recorder, replay) know what every service carries.

use crate::schema::{Described, StructDesc};
use crate::*;

/// Name and QoS of one pub/sub service (its event service has the same name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSpec {
    /// Name without the graph prefix, e.g. "robot/state".
    pub name: &'static str,
    /// The sample type it carries.
    pub sample: StructDesc,
    /// Nominal rate in Hz (informational; used by tools for rate checks).
    pub rate_hz: u32,
    /// Samples a new subscriber receives from the past (on the publisher's next send).
    pub history: usize,
    /// Depth of each subscriber's queue: one second of data, so a slow reader such as the
    /// recorder loses nothing while it closes a chunk.
    pub buffer: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
}

const fn spec<T: Sample>(
    name: &'static str,
    rate_hz: u32,
    history: usize,
    max_publishers: usize,
) -> ServiceSpec {
    ServiceSpec {
        name,
        sample: <T as Described>::DESC,
        rate_hz,
        history,
        buffer: if rate_hz as usize > history {
            rate_hz as usize
        } else {
            history
        },
        max_publishers,
        max_subscribers: 16,
        max_nodes: 32,
    }
}

/// Raw EMG at 2 kHz. One second of history lets a fresh estimator warm its filters.
pub const EMG: ServiceSpec = spec::<EmgSample>("sensors/emg", 2000, 2000, 4);
pub const FT: ServiceSpec = spec::<Wrench>("sensors/ft", 200, 1, 4);
pub const MOCAP: ServiceSpec = spec::<MocapFrame>("sensors/mocap", 200, 1, 4);
/// Two publishers during a hot-swap of the estimator, plus replay.
pub const STIFFNESS: ServiceSpec = spec::<StiffnessEstimate>("estimator/stiffness", 1000, 1, 4);
pub const ROBOT_STATE: ServiceSpec = spec::<RobotState>("robot/state", 1000, 1, 4);
pub const SOLVER_MIN_EFFORT: ServiceSpec = spec::<JointTarget>("solver/min_effort", 1000, 1, 4);
pub const SOLVER_CMS_CDS: ServiceSpec = spec::<JointTarget>("solver/cms_cds", 1000, 1, 4);
/// The robot states each solver handled without a target (monitor mode, skipped).
pub const SOLVER_MIN_EFFORT_IDLE: ServiceSpec =
    spec::<SolverIdle>("solver/min_effort/idle", 1000, 1, 4);
pub const SOLVER_CMS_CDS_IDLE: ServiceSpec = spec::<SolverIdle>("solver/cms_cds/idle", 1000, 1, 4);
/// The FRI measurements fri-bridge answered, as received.
pub const FRI_RECEIVED: ServiceSpec = spec::<FriReceived>("robot/fri_received", 1000, 1, 4);
pub const ROBOT_COMMAND: ServiceSpec = spec::<JointCommand>("robot/command", 1000, 1, 4);
pub const TRACE_LOOP: ServiceSpec = spec::<LoopTrace>("trace/loop", 1000, 1, 4);
/// robot-sim's view of every FRI cycle (published without a wake-up: readers poll).
pub const TRACE_ROBOT: ServiceSpec = spec::<RobotTrace>("trace/robot", 1000, 1, 4);
/// Every process publishes here.
pub const HEARTBEAT: ServiceSpec = ServiceSpec {
    max_publishers: 32,
    ..spec::<Heartbeat>("system/heartbeat", 10, 1, 32)
};

/// The links' clock exchange between two sites (`teleimp link`); crosses both ways.
pub const LINK_CLOCK: ServiceSpec = spec::<LinkClock>("link/clock", 10, 0, 2);
/// Every sample that crossed the link, as it arrived on this site (`teleimp link`).
pub const LINK_ARRIVALS: ServiceSpec = spec::<LinkArrival>("link/arrivals", 1200, 1, 2);

/// A standby estimator's estimates during a hot-swap (compared with estimator/stiffness
/// before the handover; no controller reads them).
pub const STIFFNESS_STANDBY: ServiceSpec =
    spec::<StiffnessEstimate>("estimator/standby", 1000, 1, 4);
/// The supervisor's [`crate::EstimatorCommand`]s. No history: a command is for the instances
/// running when it is sent.
pub const ESTIMATOR_CONTROL: ServiceSpec =
    spec::<crate::EstimatorCommand>("estimator/control", 10, 0, 2);

/// The supervisor's [`crate::control::BridgeCommand`]s (engage, disengage). No history: a
/// restarted bridge starts as its configuration says.
pub const BRIDGE_CONTROL: ServiceSpec =
    spec::<crate::control::BridgeCommand>("bridge/control", 10, 0, 2);

/// The control channel of the CLI to the running supervisor (request-response, with an
/// event service of the same name for wake-ups in both directions).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlSpec {
    pub name: &'static str,
    /// Clients at once (`teleimp status` from several terminals, tests).
    pub max_clients: usize,
    pub max_servers: usize,
    pub max_nodes: usize,
}

pub const CONTROL: ControlSpec = ControlSpec {
    name: "system/control",
    max_clients: 8,
    max_servers: 2,
    max_nodes: 16,
};

/// All services, for tools that walk the whole graph (status, record).
pub const ALL: [ServiceSpec; 16] = [
    EMG,
    FT,
    MOCAP,
    STIFFNESS,
    ROBOT_STATE,
    SOLVER_MIN_EFFORT,
    SOLVER_CMS_CDS,
    ROBOT_COMMAND,
    TRACE_LOOP,
    TRACE_ROBOT,
    HEARTBEAT,
    LINK_CLOCK,
    LINK_ARRIVALS,
    SOLVER_MIN_EFFORT_IDLE,
    SOLVER_CMS_CDS_IDLE,
    FRI_RECEIVED,
];

/// Environment variable that carries the graph prefix to every process.
pub const PREFIX_ENV: &str = "TELEIMP_PREFIX";
/// Environment variable that names the site of a graph split over two sites (`[graph]
/// site`): each site is its own iceoryx2 domain, so both sites of one graph (same prefix,
/// same service names) can also run on one host, linked by `teleimp link`.
pub const SITE_ENV: &str = "TELEIMP_SITE";

/// A prefix or site name that cannot be one: `what` ("prefix", "site") and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NameError {
    TooLong {
        what: &'static str,
        name: String,
        max_len: usize,
    },
    BadChar {
        what: &'static str,
        name: String,
        c: char,
    },
}

impl core::fmt::Display for NameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            NameError::TooLong {
                what,
                name,
                max_len,
            } => {
                write!(f, "{what} '{name}' is longer than {max_len} characters")
            }
            NameError::BadChar { what, name, c } => write!(
                f,
                "{what} '{name}' contains '{c}'; use only letters, digits, '-' and '_'"
            ),
        }
    }
}

impl std::error::Error for NameError {}

/// Characters allowed in a prefix: it becomes part of service names and of file names.
pub fn validate_prefix(prefix: &str) -> Result<(), NameError> {
    validate_name("prefix", prefix, 32)
}

/// Characters allowed in a site name (empty: a graph on one site): it becomes part of the
/// domain's file names.
pub fn validate_site(site: &str) -> Result<(), NameError> {
    validate_name("site", site, 16)
}

fn validate_name(what: &'static str, name: &str, max_len: usize) -> Result<(), NameError> {
    if name.len() > max_len {
        let name = name.to_string();
        return Err(NameError::TooLong {
            what,
            name,
            max_len,
        });
    }
    match name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        Some(c) => Err(NameError::BadChar {
            what,
            name: name.to_string(),
            c,
        }),
        None => Ok(()),
    }
}

/// The full service name under a graph prefix: "PREFIX/name", or "name" without one.
pub fn full_name(prefix: &str, spec: &ServiceSpec) -> String {
    prefixed(prefix, spec.name)
}

/// "PREFIX/name", or "name" without a prefix.
pub fn prefixed(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}/{name}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_prefixed() {
        let mut names: Vec<_> = ALL.iter().map(|s| s.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), ALL.len());
        assert_eq!(full_name("t1", &ROBOT_STATE), "t1/robot/state");
        assert_eq!(full_name("", &ROBOT_STATE), "robot/state");
    }

    #[test]
    fn every_buffer_holds_a_second_and_the_history() {
        for s in ALL {
            assert!(s.buffer >= s.rate_hz as usize, "{}", s.name);
            assert!(s.buffer >= s.history, "{}", s.name);
        }
        const { assert!(EMG.history >= 2000) };
        const { assert!(STIFFNESS.max_publishers >= 2) };
    }

    #[test]
    fn prefixes_are_checked() {
        assert!(validate_prefix("test_12-a").is_ok());
        assert!(validate_prefix("a/b").is_err());
        assert!(validate_prefix(&"a".repeat(33)).is_err());
    }
}

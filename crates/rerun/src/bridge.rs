//! fri-bridge's answers re-run: each recorded measurement (robot/fri_received) through
//! fri-bridge's own cycle (`teleimp_bridge::Cycle`: the targets of the last state
//! published, the soft switch, the blend, the safety layer, the engagement), given what
//! the recorded robot/command says that answer used (the targets, the F/T sample, the
//! estimate and the supervisor's request, by stamp), and every robot/command compared to
//! the bit. The targets fed are the recorded ones, which the solvers' re-run checks.

use std::collections::HashMap;

use bytemuck::bytes_of;
use ipc_types::schema::{Described, FieldType, Scalar, StructDesc};
use ipc_types::{BridgeCommand, FriBridgeCounters, FriReceived, JointCommand, JointTarget};
use ipc_types::{StiffnessEstimate, Wrench};
use teleimp_bridge::{Cycle, Remote};
use teleimp_fri::Measurement;

use crate::{diverge, Report};

/// What the bridge's re-run reads from a recording.
#[derive(Debug, Default)]
pub struct Recorded {
    pub received: Vec<FriReceived>,
    pub commands: Vec<JointCommand>,
    /// (min-effort, CMS-CDS).
    pub targets: [Vec<JointTarget>; 2],
    pub ft: Vec<Wrench>,
    pub estimates: Vec<StiffnessEstimate>,
    pub requests: Vec<BridgeCommand>,
}

fn by_stamp<T: ipc_types::Sample>(v: &[T]) -> HashMap<u64, &T> {
    v.iter().map(|s| (s.header().stamp_ns, s)).collect()
}

/// Re-runs `remote` (fri-bridge's configuration) over the recording: from the bridge's
/// first answer (robot/command seq 0), or none if the recording does not hold it.
pub fn bridge(service: &str, remote: Remote, rec: &Recorded) -> Report {
    let mut report = Report::new(service);
    let mut commands: Vec<&JointCommand> = rec.commands.iter().collect();
    commands.sort_by_key(|c| c.header.seq);
    if commands.first().is_some_and(|c| c.header.seq != 0) {
        report.before_engagement = commands.len() as u64;
        return report;
    }
    let received: HashMap<u64, &FriReceived> = by_stamp(&rec.received);
    let targets = [by_stamp(&rec.targets[0]), by_stamp(&rec.targets[1])];
    let (ft, estimates, requests) = (
        by_stamp(&rec.ft),
        by_stamp(&rec.estimates),
        by_stamp(&rec.requests),
    );
    let mut cycle = Cycle::new(remote);
    let mut counters = FriBridgeCounters::default();
    for (k, c) in commands.into_iter().enumerate() {
        report.compared += 1;
        let (seq, used, recv_ns) = (c.header.seq, &c.inputs, c.header.origin_ns);
        let Some(msr) = received
            .get(&recv_ns)
            .and_then(|r| Some((Measurement::decode(r.bytes()).ok()?, r.kernel_ns)))
        else {
            diverge(
                &mut report,
                service,
                seq,
                "robot/fri_received",
                "recorded",
                "missing or not decodable",
            );
            continue;
        };
        let (msr, kernel_ns) = msr;
        if k > 0 {
            let running = [used.running & 1 != 0, used.running & 2 != 0];
            let wrench = ft.get(&used.ft_stamp_ns).map(|w| **w);
            let estimate = estimates.get(&used.estimate_stamp_ns).map(|e| **e);
            cycle.next((wrench, used.ft_publishing != 0), estimate, running);
            if let Some(r) = requests.get(&used.request_stamp_ns) {
                cycle.control(r, &mut counters);
            }
        }
        if let Some(state) = cycle.state_before(&msr, recv_ns) {
            cycle.published(&state, 0);
        }
        let (mut wait, mut stamps) = cycle.wait(&msr, kernel_ns, recv_ns);
        let stamped = [used.min_effort_stamp_ns, used.cms_cds_stamp_ns];
        let chosen: [Option<JointTarget>; 2] =
            core::array::from_fn(|i| targets[i].get(&stamped[i]).map(|t| **t));
        wait.done(&chosen);
        let (answer, _) = cycle.answer(&msr, &wait, &mut counters);
        stamps.sent_ns = c.header.stamp_ns;
        let (mut command, _) = cycle.sent(&answer, &stamps, true, &mut counters);
        command.header.seq = seq;
        if let Some(state) = cycle.state_after(&msr, &answer, recv_ns) {
            cycle.published(&state, 0);
        }
        match first_difference(c, &command) {
            None => report.identical += 1,
            Some((field, a, b)) => diverge(&mut report, service, seq, &field, &a, &b),
        }
    }
    report
}

/// The first field of two commands that differs in its bytes: name (nested fields dotted,
/// array entries with their index), recorded and re-run values.
fn first_difference(a: &JointCommand, b: &JointCommand) -> Option<(String, String, String)> {
    let (x, y) = (bytes_of(a), bytes_of(b));
    let at = (0..x.len()).find(|&i| x[i] != y[i])?;
    let (name, float) = field_at(&JointCommand::DESC, 0, at)?;
    // Every field is made of 8-byte words at 8-byte offsets (ipc-types' layout rule).
    let o = at / 8 * 8;
    let show = |v: &[u8]| {
        let w = u64::from_le_bytes(v[o..o + 8].try_into().unwrap_or([0; 8]));
        if float {
            format!("{:e}", f64::from_bits(w))
        } else {
            w.to_string()
        }
    };
    Some((name, show(x), show(y)))
}

/// The field of `desc`, placed at `base` in the sample, that holds byte `at`: its name and
/// whether it is an f64.
fn field_at(desc: &StructDesc, base: usize, at: usize) -> Option<(String, bool)> {
    let f =
        (desc.fields.iter()).find(|f| (base + f.offset..base + f.offset + f.size).contains(&at))?;
    let start = base + f.offset;
    match f.ty {
        FieldType::Struct(inner) => {
            field_at(inner, start, at).map(|(name, float)| (format!("{}.{name}", f.name), float))
        }
        FieldType::Scalar(s) => Some((f.name.to_string(), s == Scalar::F64)),
        FieldType::Array(s, _) => Some((
            format!("{}[{}]", f.name, (at - start) / 8),
            s == Scalar::F64,
        )),
    }
}

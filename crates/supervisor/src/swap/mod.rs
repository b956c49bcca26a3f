//! `teleimp swap NAME`: replaces a `hot_swap` process under the running graph without a
//! gap in its stream.
//!
//! 1. standby start: the candidate starts with `--standby`; it warms up (the estimator:
//!    its filters from the EMG history) and computes every sample, publishing on the
//!    standby stream only;
//! 2. warm-up: the supervisor compares the candidate's samples with the running ones of
//!    the same seq until [`WARM_MATCHES`] in a row agree within the tolerance;
//! 3. handover at a seq boundary S a little ahead of both: the old instance publishes up
//!    to S, the candidate from S + 1, so the consumers see one stream without a gap or a
//!    repeat, each sample carrying its producer's instance id;
//! 4. the candidate is promoted into the slot, and the old instance is stopped.
//!
//! A candidate that exits, stays silent or does not agree is stopped and the old instance
//! keeps publishing. When the old instance ends before the handover is done, the candidate,
//! already warm, takes over the main stream at once instead of a cold restart of the old one
//! ([`decide::orphaned`]). Every step is timed and reported as it happened.
//!
//! The steps are the same for every process; what is the process's own (its streams, how
//! two samples compare, the command that moves the window) is a [`HotSwapStream`], chosen
//! by the program's file name ([`HotSwaps::open`]). The decisions are in [`decide`]; the
//! slot is changed only through [`Sup`]'s slot methods.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{ipc, WaitSet};
use ipc_types::control::{text, ControlRequest};
use ipc_types::{process_state, Sample};
use teleimp_handover::Window;
use teleimp_runtime::Context;

use crate::child::describe;
use crate::error::Error;
use crate::logs;
use crate::supervise::{Candidate, Ports, Sup};

pub mod decide;
mod estimator;
mod stream;

use decide::{Agreement, Handover, Matcher, Orphaned, Running, WarmUp, WARM_MATCHES};
use stream::{HotSwapStream, SwapSample, Taps};

/// Running samples kept for matching (two seconds at 1 kHz).
const KEEP: u64 = 2000;
/// How long the handover may take to show the candidate's first sample on the main stream.
const HANDOVER_TIMEOUT: Duration = Duration::from_secs(2);
/// How long the old instance's last sample (the boundary's) is waited for on the main stream
/// before the old instance is stopped anyway. The candidate holds its first samples back
/// until that one is out, for at most 100 ms (teleimp_handover::HOLD_MAX).
const LAST_OLD_TIMEOUT: Duration = Duration::from_millis(500);

/// A swap that failed, with its timeline up to the failure (the last line says why).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SwapFailed {
    pub timeline: String,
}

impl std::fmt::Display for SwapFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.timeline)
    }
}

impl std::error::Error for SwapFailed {}

/// The hot-swappable processes of the graph, each with its stream, opened once.
pub struct HotSwaps {
    streams: Vec<(String, Box<dyn Swappable>)>,
}

impl HotSwaps {
    /// Opens the stream of every `hot_swap` slot whose program has one: the program is
    /// the file name of the graph's `binary` (so a swap to another build keeps it).
    pub fn open(sup: &Sup) -> Result<Self, Error> {
        let mut streams = Vec::new();
        for slot in sup.slots().iter().filter(|s| s.spec().hot_swap) {
            if let Some(stream) = open_stream(&program(&slot.spec().binary), sup.context())? {
                streams.push((slot.name().to_string(), stream));
            }
        }
        Ok(Self { streams })
    }

    /// Runs a SWAP request; the answer is the timeline (also when it failed).
    pub fn swap(
        &self,
        sup: &mut Sup,
        ports: &Ports,
        req: &ControlRequest,
    ) -> Result<String, SwapFailed> {
        let mut tl = Timeline {
            t0: Instant::now(),
            lines: Vec::new(),
        };
        match self
            .plan(sup, req)
            .and_then(|(plan, s)| s.run(sup, ports, &plan, &mut tl))
        {
            Ok(()) => Ok(tl.lines.join("\n")),
            Err(e) => {
                tl.at(&format!("swap failed: {e}"));
                Err(SwapFailed {
                    timeline: tl.lines.join("\n"),
                })
            }
        }
    }

    /// The swap `req` asks for, checked, and the stream it hands over.
    fn plan(&self, sup: &Sup, req: &ControlRequest) -> Result<(Plan, &dyn Swappable), Error> {
        let name = text(&req.name);
        let i = sup.slot_index(&name)?;
        let slot = sup.slot(i);
        decide::swappable(&name, slot.spec().hot_swap, slot.running(), slot.health())?;
        let stream = self
            .streams
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, s)| s.as_ref())
            .ok_or_else(|| {
                format!(
                    "{name} has hot_swap = true, but its program {} has no hot-swap stream \
                     (known: {})",
                    program(&slot.spec().binary),
                    HOT_SWAPPABLE.join(", ")
                )
            })?;
        let binary = match text(&req.binary) {
            b if b.is_empty() => slot.binary().to_path_buf(),
            b => PathBuf::from(b),
        };
        let args = match text(&req.config) {
            c if c.is_empty() => slot.args().to_vec(),
            c => decide::with_config(slot.args(), &c, stream.config_flags()),
        };
        let plan = Plan {
            slot: i,
            name,
            binary,
            args,
            tolerance: decide::tolerance(req.tolerance)?,
            timeout: Duration::from_secs_f64(sup.settings().swap_timeout_s),
            old_pid: slot.pid(),
            old_instance: slot.instance(),
            log: slot.log().to_path_buf(),
        };
        Ok((plan, stream))
    }
}

/// The file name of a graph's `binary`.
fn program(binary: &str) -> String {
    Path::new(binary)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The programs [`open_stream`] knows.
const HOT_SWAPPABLE: [&str; 1] = [estimator::PROGRAM];

/// The stream of `program`, opened, if it is hot-swappable. A new hot-swappable process:
/// its [`HotSwapStream`] here and in [`HOT_SWAPPABLE`].
fn open_stream(program: &str, ctx: &Context) -> Result<Option<Box<dyn Swappable>>, Error> {
    Ok(match program {
        estimator::PROGRAM => {
            Some(Box::new(estimator::Estimator::open(ctx)?) as Box<dyn Swappable>)
        }
        _ => None,
    })
}

/// One swap, checked: what replaces what.
struct Plan {
    slot: usize,
    name: String,
    binary: PathBuf,
    args: Vec<String>,
    tolerance: f64,
    timeout: Duration,
    /// The running instance: its pid and id.
    old_pid: u64,
    old_instance: u64,
    log: PathBuf,
}

/// A [`HotSwapStream`] as the swap holds it (whatever its sample type).
trait Swappable {
    fn config_flags(&self) -> &'static [&'static str];
    fn run(
        &self,
        sup: &mut Sup,
        ports: &Ports,
        plan: &Plan,
        tl: &mut Timeline,
    ) -> Result<(), Error>;
}

impl<S: HotSwapStream> Swappable for S {
    fn config_flags(&self) -> &'static [&'static str] {
        S::CONFIG_FLAGS
    }
    fn run(
        &self,
        sup: &mut Sup,
        ports: &Ports,
        plan: &Plan,
        tl: &mut Timeline,
    ) -> Result<(), Error> {
        swap_with(self, sup, ports, plan, tl)
    }
}

/// The swap's events with their time since the standby start.
struct Timeline {
    t0: Instant,
    lines: Vec<String>,
}

impl Timeline {
    fn at(&mut self, what: &str) {
        let line = format!("+{:>6.1} ms  {what}", self.t0.elapsed().as_secs_f64() * 1e3);
        println!("  swap {line}");
        self.lines.push(line);
    }
}

/// The two streams as the supervisor sees them during a swap.
struct Streams<S: HotSwapStream> {
    taps: Taps<S::Sample>,
    seen: Matcher<S::Sample>,
}

impl<S: HotSwapStream> Streams<S> {
    /// Takes in what arrived: every main sample, the standby samples of `candidate`.
    fn drain(&mut self, candidate: u64) -> Result<(), Error> {
        let seen = &mut self.seen;
        self.taps
            .main
            .receive_all(|s| seen.running(s.header().seq, *s))?;
        self.taps.standby.receive_all(|s| {
            if s.instance() == candidate {
                seen.candidate(s.header().seq, *s);
            }
        })?;
        seen.prune();
        Ok(())
    }
}

/// The swap of `plan` with `stream`.
fn swap_with<S: HotSwapStream>(
    stream: &S,
    sup: &mut Sup,
    ports: &Ports,
    plan: &Plan,
    tl: &mut Timeline,
) -> Result<(), Error> {
    let (name, old_pid, old_instance) = (&plan.name, plan.old_pid, plan.old_instance);
    // Listening before the candidate starts, so none of its samples is missed.
    let mut streams = Streams::<S> {
        taps: stream.subscribe(sup.context())?,
        seen: Matcher::new(KEEP),
    };
    let ws = sup.context().waitset()?;
    let _guards = ports.attach(&ws)?;
    tl.t0 = Instant::now();
    let candidate = sup.spawn_candidate(plan.slot, plan.binary.clone(), plan.args.clone())?;
    let (pid, instance) = (candidate.pid(), candidate.instance());
    tl.at(&format!(
        "standby start: {name} instance {instance}, pid {pid} ({} {}); running: instance \
         {old_instance}, pid {old_pid}",
        plan.binary.display(),
        plan.args.join(" ")
    ));

    let mut attempt = Attempt {
        stream,
        ports,
        ws: &ws,
        plan,
        tl: &mut *tl,
        streams: &mut streams,
        candidate,
        agreement: Agreement::new(plan.tolerance, WARM_MATCHES),
    };
    let outcome = attempt.warm_up(sup).and_then(|step| match step {
        Step::Ready => attempt.hand_over(sup),
        ended => Ok(ended),
    });
    match outcome {
        Ok(Step::Ready) => {}
        Ok(Step::RunningEnded { during }) => return attempt.take_over(sup, during),
        Err(e) => {
            let Attempt { candidate, tl, .. } = attempt;
            let how = sup.retire(&format!("{name} (candidate)"), candidate.into_child());
            tl.at(&format!(
                "candidate stopped ({how}); {}",
                what_runs(sup, plan)
            ));
            return Err(e);
        }
    }
    let Attempt { candidate, .. } = attempt;

    // The candidate is the process of the slot now; what the slot held is stopped.
    let running = Running::of(sup.slot(plan.slot).pid(), old_pid);
    let t_stop = Instant::now();
    let previous = sup.promote(plan.slot, candidate);
    let stopped = previous.map(|old| sup.retire(&format!("{name} (instance {old_instance})"), old));
    let ms = t_stop.elapsed().as_secs_f64() * 1e3;
    tl.at(&match (running, stopped) {
        (Running::Same, Some(how)) => {
            format!("old stop: instance {old_instance} (pid {old_pid}) {how} after {ms:.1} ms")
        }
        (_, Some(how)) => format!(
            "old stop: instance {old_instance} (pid {old_pid}) had ended; its restart {how} \
             after {ms:.1} ms"
        ),
        (_, None) => format!("old stop: instance {old_instance} (pid {old_pid}) had ended"),
    });
    logs::note(
        &plan.log,
        &format!(
            "swap: instance {old_instance} (pid {old_pid}) replaced by instance {instance} \
             (pid {pid})"
        ),
    );
    tl.at(&format!(
        "swap done: {name} is instance {instance} (pid {pid})"
    ));
    Ok(())
}

/// What the slot runs now that a swap has stopped its candidate, for the timeline: the
/// instance the swap began with, or what became of it.
fn what_runs(sup: &Sup, plan: &Plan) -> String {
    let slot = sup.slot(plan.slot);
    let (old, old_pid) = (plan.old_instance, plan.old_pid);
    match Running::of(slot.pid(), old_pid) {
        Running::Same => format!("instance {old} (pid {old_pid}) keeps running"),
        Running::Gone => format!(
            "instance {old} (pid {old_pid}) had ended ({}); the slot's restart policy decides \
             (health {})",
            slot.last_exit(),
            ipc_types::control::health::name(slot.health())
        ),
        Running::Restarted => format!(
            "instance {old} (pid {old_pid}) had ended ({}); its restart, instance {} (pid {}), \
             runs",
            slot.last_exit(),
            slot.instance(),
            slot.pid()
        ),
    }
}

/// How a candidate's attempt came out when nothing failed.
enum Step {
    /// Warmed up, or handed over.
    Ready,
    /// The running instance ended `during` the warm-up or the handover.
    RunningEnded { during: &'static str },
}

/// One candidate's way from standby to taking over, with what it needs on the way.
struct Attempt<'a, S: HotSwapStream> {
    stream: &'a S,
    ports: &'a Ports,
    ws: &'a WaitSet<ipc::Service>,
    plan: &'a Plan,
    tl: &'a mut Timeline,
    streams: &'a mut Streams<S>,
    candidate: Candidate,
    agreement: Agreement,
}

impl<S: HotSwapStream> Attempt<'_, S> {
    /// Waits until the candidate agrees with the running instance.
    fn warm_up(&mut self, sup: &mut Sup) -> Result<Step, Error> {
        let (pid, instance) = (self.candidate.pid(), self.candidate.instance());
        let agreement = &mut self.agreement;
        let (mut heard, mut matched) = (false, false);
        let mut verdict = WarmUp::Wait;
        let mut exit = String::new();
        let done = sup.wait_for(self.ports, self.ws, self.plan.timeout, |sup| {
            let ended = self.candidate.try_wait()?;
            let running = Running::of(sup.slot(self.plan.slot).pid(), self.plan.old_pid);
            if let Some(status) = ended {
                exit = describe(&status);
            } else if running == Running::Same {
                if !heard {
                    if let Some((hb, _)) = sup.heard_from(pid) {
                        heard = true;
                        self.tl.at(&format!(
                            "first heartbeat of the candidate ({})",
                            process_state::name(hb.state)
                        ));
                    }
                }
                self.streams.drain(instance)?;
                for rel in self
                    .streams
                    .seen
                    .matches(|c, r| self.stream.difference(c, r))
                {
                    if !matched {
                        matched = true;
                        self.tl.at(&format!(
                            "warm-up: first {} matched with the running one (rel. difference \
                             {rel:.2e})",
                            S::SAMPLE
                        ));
                    }
                    agreement.add(rel);
                }
            }
            verdict = decide::warm_up(ended.is_some(), running, agreement.agreed());
            Ok(verdict != WarmUp::Wait)
        })?;
        match verdict {
            WarmUp::CandidateEnded => {
                return Err(format!(
                    "the candidate {exit} during warm-up; its log {}:\n    {}",
                    self.plan.log.display(),
                    logs::tail(&self.plan.log, 4)
                )
                .into())
            }
            WarmUp::RunningEnded => return Ok(Step::RunningEnded { during: "warm-up" }),
            WarmUp::Ready | WarmUp::Wait => {}
        }
        if let Some(why) = sup.stop_reason() {
            return Err(format!("the graph is stopping ({why})").into());
        }
        if !done {
            return Err(format!(
                "the candidate did not agree with the running instance within {:.1} s ({}; \
                 last relative difference {:.2e}, tolerance {:.1e})",
                self.plan.timeout.as_secs_f64(),
                if heard {
                    "heartbeat seen"
                } else {
                    "no heartbeat"
                },
                agreement.last,
                self.plan.tolerance
            )
            .into());
        }
        self.tl.at(&format!(
            "warm-up done: {WARM_MATCHES} {}s in a row within {:.1e} (worst {:.2e})",
            S::SAMPLE,
            self.plan.tolerance,
            agreement.worst_in_run
        ));
        Ok(Step::Ready)
    }

    /// Moves the main stream from the old instance to the new one at a boundary ahead of
    /// both.
    fn hand_over(&mut self, sup: &mut Sup) -> Result<Step, Error> {
        let (old, new) = (self.plan.old_instance, self.candidate.instance());
        self.streams.drain(new)?;
        let boundary = decide::boundary(
            self.streams.seen.newest_running(),
            self.streams.seen.newest_candidate(),
        );
        let (old_window, new_window) = Window::handover(boundary);
        self.stream.send_window(old, old_window)?;
        self.stream.send_window(new, new_window)?;
        self.tl.at(&format!(
            "handover: instance {old} publishes up to seq {boundary}, instance {new} from {}",
            boundary + 1
        ));
        let mut exit = None;
        let mut old_ended = false;
        let passed = sup.wait_for(self.ports, self.ws, HANDOVER_TIMEOUT, |sup| {
            if let Some(status) = self.candidate.try_wait()? {
                exit = Some(describe(&status));
                return Ok(true);
            }
            self.streams.drain(new)?;
            old_ended =
                Running::of(sup.slot(self.plan.slot).pid(), self.plan.old_pid) != Running::Same;
            Ok(old_ended || self.streams.seen.newest_running() > boundary)
        })?;
        if old_ended && exit.is_none() && self.streams.seen.newest_running() <= boundary {
            return Ok(Step::RunningEnded { during: "handover" });
        }
        let taken = self.streams.seen.running_after(boundary).copied();
        let first_after = taken.map(|t| (t.header().seq, t.instance()));
        let failed = match decide::handover(exit.is_some(), passed, first_after, new) {
            Handover::Done => None,
            Handover::CandidateEnded => Some(format!(
                "the candidate {} during the handover",
                exit.unwrap_or_default()
            )),
            Handover::NothingAfterBoundary => Some(format!(
                "no {} after the boundary within {} s",
                S::SAMPLE,
                HANDOVER_TIMEOUT.as_secs()
            )),
            Handover::OldMissedBoundary { seq, instance } => Some(format!(
                "seq {seq} came from instance {instance} (the old instance missed the boundary)"
            )),
        };
        if let Some(f) = failed {
            // Back to the old instance: a gap is possible, a repeat is not.
            self.stream.send_window(old, Window::ALL)?;
            self.stream.send_window(new, Window::NONE)?;
            return Err(f.into());
        }
        let taken = taken.expect("a done handover has a sample after the boundary");
        // The old instance is stopped only once its last sample is out (or it ended, or it is
        // too late for it): a slow old instance is not cut off before the boundary.
        let slot = self.plan.slot;
        sup.wait_for(self.ports, self.ws, LAST_OLD_TIMEOUT, |sup| {
            self.streams.drain(new)?;
            let running = Running::of(sup.slot(slot).pid(), self.plan.old_pid);
            Ok(running != Running::Same || self.streams.seen.running_at(boundary).is_some())
        })?;
        let last_old = self.streams.seen.running_at(boundary).copied();
        let detail = match last_old {
            Some(o) if taken.header().seq == boundary + 1 => format!(
                "seq {} from instance {}, seq {} from instance {new}: {:.3} ms apart, relative \
                 difference {:.2e}",
                o.header().seq,
                o.instance(),
                taken.header().seq,
                taken.header().stamp_ns.saturating_sub(o.header().stamp_ns) as f64 * 1e-6,
                self.stream.difference(&taken, &o)
            ),
            _ => format!(
                "first {} of instance {new} is seq {} (seq {boundary} not seen)",
                S::SAMPLE,
                taken.header().seq
            ),
        };
        self.tl.at(&format!("handover done: {detail}"));
        Ok(Step::Ready)
    }

    /// The running instance ended `during` the warm-up or the handover: the candidate takes
    /// the main stream over at once (every seq from now), becomes the slot's process, and a
    /// restart of the old instance (pending, or already started) is cancelled; unless the
    /// candidate disagreed ([`decide::orphaned`]): then it is stopped and the slot's restart
    /// policy decides, as without a swap.
    fn take_over(self, sup: &mut Sup, during: &'static str) -> Result<(), Error> {
        let Attempt {
            stream,
            ports,
            ws,
            plan,
            tl,
            streams,
            candidate,
            agreement,
        } = self;
        let (name, old, old_pid) = (&plan.name, plan.old_instance, plan.old_pid);
        let (new, pid) = (candidate.instance(), candidate.pid());
        streams.drain(new)?;
        let last_old = streams.seen.newest_running();
        let exit = sup.slot(plan.slot).last_exit().to_string();
        tl.at(&format!(
            "instance {old} (pid {old_pid}) ended during the {during} ({exit}); its last {} on \
             the main stream: seq {last_old}",
            S::SAMPLE
        ));
        let verdict = match sup.stop_reason() {
            Some(stopping) => Orphaned::Stop {
                why: format!("the graph is stopping ({stopping})"),
            },
            None => decide::orphaned(&agreement),
        };
        if let Orphaned::Stop { why } = verdict {
            let how = sup.retire(&format!("{name} (candidate)"), candidate.into_child());
            tl.at(&format!(
                "candidate stopped ({how}), not promoted: {why}; {}",
                what_runs(sup, plan)
            ));
            return Err(format!("instance {old} ended during the {during}: {why}").into());
        }
        stream.send_window(new, Window::ALL)?;
        let restart = match sup.promote(plan.slot, candidate) {
            Some(restarted) => format!(
                "the restart of instance {old} already running (pid {}) {}",
                restarted.id(),
                sup.retire(&format!("{name} (restart of instance {old})"), restarted)
            ),
            None => format!("no cold restart of instance {old}"),
        };
        tl.at(&format!(
            "takeover: instance {new} (pid {pid}), warm ({} of {WARM_MATCHES} {}s agreed so \
             far), publishes every seq on the main stream now; {restart}",
            agreement.in_a_row,
            S::SAMPLE
        ));
        let first = sup.wait_for(ports, ws, HANDOVER_TIMEOUT, |_| {
            streams.drain(new)?;
            Ok(streams
                .seen
                .running_after(last_old)
                .is_some_and(|s| s.instance() == new))
        })?;
        match streams.seen.running_after(last_old).copied() {
            Some(s) if first => tl.at(&format!(
                "first {} of instance {new} on the main stream: seq {} ({} seqs after instance \
                 {old}'s last not published)",
                S::SAMPLE,
                s.header().seq,
                s.header().seq - last_old - 1
            )),
            _ => tl.at(&format!(
                "no {} of instance {new} on the main stream within {} s: the slot's stall \
                 check watches it from here",
                S::SAMPLE,
                HANDOVER_TIMEOUT.as_secs()
            )),
        }
        logs::note(
            &plan.log,
            &format!(
                "swap: instance {old} (pid {old_pid}) ended during the {during}; instance {new} \
                 (pid {pid}) took over"
            ),
        );
        tl.at(&format!(
            "swap done: {name} is instance {new} (pid {pid}), taken over from instance {old} \
             that had ended"
        ));
        Ok(())
    }
}

//! replay: publishes the samples of a recording on their services, in file order (the
//! recorder's receive order), each at its original time relative to the first
//! (publish_time, the sample's stamp) divided by --speed, so the estimator and the solvers
//! run on recorded input.
//!
//! The file is read once completely before anything is published: a truncated or damaged
//! file is refused with its reason, not half replayed. The samples go out as recorded
//! except for header.seq, which the replay's publisher numbers itself (like any publisher;
//! the recorded numbering is in the file), so --loop keeps seq increasing. Heartbeats are
//! not replayed unless selected explicitly: they would announce processes that are not
//! running.

mod plan;
mod sinks;

use std::collections::HashMap;
use std::time::Duration;

use ipc_types::{monotonic_ns, ReplayCounters};
use teleimp_recording::{Reader, RecordedMessage};
use teleimp_runtime::clock::sleep_until_at_most;
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::progress::Progress;
use teleimp_runtime::{Context, ProcessArgs};

use plan::{Args, Plan};
use sinks::Sink;

struct Replay {
    plan: Plan,
    sinks: HashMap<String, Box<dyn Sink>>,
    reader: Reader,
    /// The next message, read and not yet due.
    next: Option<RecordedMessage>,
    pass_start: u64,
    done: bool,
    progress: Progress,
    counters: ReplayCounters,
}

impl Node for Replay {
    const NAME: &'static str = "replay";
    type Args = Args;
    type Counters = ReplayCounters;
    type Prepared = Plan;

    fn prepare(args: Args) -> Result<Plan, Error> {
        Plan::read(args)
    }

    fn open(ctx: &Context, _: &ProcessArgs, plan: Plan) -> Result<Self, Error> {
        let (a, c) = (&plan.args, &plan.channels);
        let total: u64 = c.iter().map(|(_, c)| c.messages).sum();
        let p1 = c
            .iter()
            .map(|(_, c)| c.last_publish_time)
            .max()
            .unwrap_or(0);
        let span_s = p1.saturating_sub(plan.p0) as f64 * 1e-9;
        let looping = if a.repeat { ", looping" } else { "" };
        let (name, file, prefix, speed) = (&ctx.name, a.file.display(), &ctx.prefix, a.speed);
        println!("{name}: {file} into graph '{prefix}', {total} messages over {span_s:.3} s at speed {speed}{looping}:");
        let mut sinks = HashMap::new();
        for (topic, c) in &plan.channels {
            sinks.insert(topic.clone(), sinks::open(ctx, topic, c.sample)?);
            println!(
                "  {topic:<22} {:<18} {:>9} messages",
                c.sample.name, c.messages
            );
        }
        Ok(Self {
            reader: Reader::open_selected(&a.file, plan.selection.clone())?,
            // A bar for one pass (a looping replay has no end to show).
            progress: Progress::new(total as f64, !a.repeat && total > 1000),
            sinks,
            plan,
            next: None,
            pass_start: monotonic_ns(),
            done: false,
            counters: ReplayCounters {
                passes: 1,
                ..Default::default()
            },
        })
    }

    /// Until the next message is due (at most `max`, so heartbeats go on).
    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        let Some(due) = self.next_due()? else {
            return Ok(false);
        };
        Ok(sleep_until_at_most(due, max))
    }

    /// Every message due by now.
    fn on_wake(&mut self) -> Result<(), Error> {
        while let Some(due) = self.next_due()? {
            if due > monotonic_ns() {
                break;
            }
            let m = self.next.take().expect("a message is due");
            self.sinks[&*m.service].send(m.bytes())?;
            self.progress.advance(1.0, "replaying");
            self.counters.published += 1;
        }
        Ok(())
    }

    fn finished(&self) -> bool {
        self.done
    }

    fn close(&mut self) -> Result<(), Error> {
        self.progress.finish();
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.counters.published
    }

    fn counters(&self) -> ReplayCounters {
        self.counters
    }

    fn summary(&self) -> String {
        let (n, passes) = (self.counters.published, self.counters.passes);
        format!("published {n} messages in {passes} pass(es)")
    }
}

impl Replay {
    /// The due time of the next selected message, read if need be; at the end of the file
    /// the next pass (--loop) or none.
    fn next_due(&mut self) -> Result<Option<u64>, Error> {
        while self.next.is_none() && !self.done {
            match self.reader.next().transpose()? {
                Some(m) if self.sinks.contains_key(&*m.service) => self.next = Some(m),
                Some(_) => {}
                None if self.plan.args.repeat => {
                    let (file, selection) = (&self.plan.args.file, self.plan.selection.clone());
                    self.reader = Reader::open_selected(file, selection)?;
                    self.pass_start = monotonic_ns();
                    self.counters.passes += 1;
                }
                None => self.done = true,
            }
        }
        let offset_ns = |m: &RecordedMessage| m.publish_time.saturating_sub(self.plan.p0) as f64;
        let at =
            |m: &RecordedMessage| self.pass_start + (offset_ns(m) / self.plan.args.speed) as u64;
        Ok(self.next.as_ref().map(at))
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Replay>("replay: a recording's samples on their services, with the original pacing")
}

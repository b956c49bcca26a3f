//! hello: the smallest teleimp node. It joins the graph, sends its heartbeat and greets
//! once a second; `teleimp up examples/hello.toml` starts it, `teleimp status` lists it.

use std::time::{Duration, Instant};

use ipc_types::NoCounters;
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, ProcessArgs};

#[derive(clap::Args)]
struct Args {}

struct Hello {
    greetings: u64,
    next: Instant,
}

impl Node for Hello {
    const NAME: &'static str = "hello";
    type Args = Args;
    type Counters = NoCounters;
    type Prepared = ();

    fn prepare(_: Args) -> Result<(), Error> {
        Ok(())
    }

    fn open(_: &Context, _: &ProcessArgs, _: ()) -> Result<Self, Error> {
        Ok(Hello {
            greetings: 0,
            next: Instant::now(),
        })
    }

    /// Sleeps until the next greeting is due, at most `max` (the heartbeat goes on).
    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        let now = Instant::now();
        std::thread::sleep(self.next.saturating_duration_since(now).min(max));
        Ok(Instant::now() >= self.next)
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        self.next += Duration::from_secs(1);
        self.greetings += 1;
        println!("hello #{}", self.greetings);
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.greetings
    }

    fn counters(&self) -> NoCounters {
        NoCounters
    }

    fn summary(&self) -> String {
        format!("said hello {} times", self.greetings)
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Hello>("hello: a heartbeat-only example node")
}

//! The 10 Hz heartbeat of every process: who it is, its state, its loop rate and its
//! process-specific counters. The supervisor and `teleimp status` read these.

use ipc_types::services::HEARTBEAT;
use ipc_types::{monotonic_ns, process_state, Heartbeat, HeartbeatCounters};

use crate::{Context, IceoryxError, Publisher};

/// Heartbeat period.
pub const PERIOD_NS: u64 = 100_000_000;

pub struct HeartbeatSender {
    publisher: Publisher<Heartbeat>,
    template: Heartbeat,
    started_ns: u64,
    last_ns: u64,
    last_ticks: u64,
}

impl HeartbeatSender {
    pub fn new(ctx: &Context, instance: u64) -> Result<Self, IceoryxError> {
        let mut template = Heartbeat {
            pid: std::process::id() as u64,
            instance,
            state: process_state::STARTING,
            ..Default::default()
        };
        template.set_name(&ctx.name);
        let now = monotonic_ns();
        Ok(Self {
            publisher: ctx.publisher(&HEARTBEAT)?,
            template,
            started_ns: now,
            last_ns: 0,
            last_ticks: 0,
        })
    }

    /// Sends a heartbeat if a period has passed since the last one (or none was sent yet).
    /// `ticks` counts the main loop's iterations; the rate is derived from it.
    pub fn maybe_send<C: HeartbeatCounters>(
        &mut self,
        state: u64,
        ticks: u64,
        counters: C,
    ) -> Result<bool, IceoryxError> {
        let now = monotonic_ns();
        if self.last_ns != 0 && now.saturating_sub(self.last_ns) < PERIOD_NS {
            return Ok(false);
        }
        self.send_at(now, state, ticks, counters)?;
        Ok(true)
    }

    /// Sends a heartbeat now (for state changes such as stopping).
    pub fn send_now<C: HeartbeatCounters>(
        &mut self,
        state: u64,
        ticks: u64,
        counters: C,
    ) -> Result<(), IceoryxError> {
        self.send_at(monotonic_ns(), state, ticks, counters)
    }

    fn send_at<C: HeartbeatCounters>(
        &mut self,
        now: u64,
        state: u64,
        ticks: u64,
        counters: C,
    ) -> Result<(), IceoryxError> {
        let rate_hz = if self.last_ns == 0 {
            0.0
        } else {
            ticks.saturating_sub(self.last_ticks) as f64 * 1e9 / (now - self.last_ns).max(1) as f64
        };
        let mut hb = self.template;
        hb.header.stamp_ns = now;
        hb.header.origin_ns = now;
        hb.state = state;
        hb.uptime_ns = now - self.started_ns;
        hb.ticks = ticks;
        hb.rate_hz = rate_hz;
        hb.counters = counters.to_array();
        hb.kind = C::KIND;
        self.publisher.send(hb)?;
        self.last_ns = now;
        self.last_ticks = ticks;
        Ok(())
    }
}

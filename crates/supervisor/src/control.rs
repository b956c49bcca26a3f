//! The server end of the control channel: iceoryx2 request-response on system/control,
//! answered between two supervision rounds. STATUS reports every slot and the other
//! heartbeat senders heard, RESTART and DOWN go to [`Sup`], SWAP to [`HotSwaps`], ENGAGE
//! and DISENGAGE to fri-bridge on bridge/control.

use std::time::Duration;

use iceoryx2::prelude::{ipc, WaitSet, WaitSetGuard};
use ipc_types::control::{
    bridge_command, command, health, put_text, text, BridgeCommand, ControlRequest,
    ControlResponse, ProcessRecord, MAX_RECORDS,
};
use ipc_types::services::{BRIDGE_CONTROL, CONTROL};
use teleimp_runtime::{Publisher, Server};

use crate::child::alive;
use crate::error::Error;
use crate::logs::last_error_line;
use crate::supervise::{Ports, Slot, Sup};
use crate::swap::HotSwaps;

/// The control channel's server, with what a SWAP needs.
pub struct ControlServer {
    server: Server<ControlRequest, ControlResponse>,
    swaps: HotSwaps,
    bridge: Publisher<BridgeCommand>,
}

impl ControlServer {
    /// The server on `sup`'s node, and the streams of its hot-swappable processes.
    pub fn open(sup: &Sup) -> Result<Self, Error> {
        Ok(Self {
            server: sup
                .context()
                .server::<ControlRequest, ControlResponse>(&CONTROL)?,
            swaps: HotSwaps::open(sup)?,
            bridge: sup.context().publisher(&BRIDGE_CONTROL)?,
        })
    }

    /// Makes a request wake `ws`.
    pub fn attach<'w, 's>(
        &'s self,
        ws: &'w WaitSet<ipc::Service>,
    ) -> Result<WaitSetGuard<'w, 's, ipc::Service>, Error> {
        Ok(ws
            .attach_notification(&self.server)
            .map_err(|e| format!("cannot attach to the WaitSet: {e:?}"))?)
    }

    /// Answers every pending request.
    pub fn serve(&self, sup: &mut Sup, ports: &Ports) -> Result<(), Error> {
        while let Some(request) = self.server.receive()? {
            let req = *request.payload();
            let name = text(&req.name);
            println!("  control: {} {name}", command::name(req.command));
            let resp = match req.command {
                command::STATUS => status(sup),
                command::RESTART => match sup.restart_now(&name) {
                    Ok(line) => reply(true, &line),
                    Err(e) => reply(false, &e.to_string()),
                },
                command::SWAP => match self.swaps.swap(sup, ports, &req) {
                    Ok(timeline) => reply(true, &timeline),
                    Err(failed) => reply(false, &failed.timeline),
                },
                command::DOWN => {
                    sup.request_stop("teleimp down");
                    reply(true, "stopping the graph")
                }
                command::ENGAGE | command::DISENGAGE => match self.engage(sup, &req) {
                    Ok(line) => reply(true, &line),
                    Err(e) => reply(false, &e.to_string()),
                },
                c => reply(false, &format!("unknown command {c}")),
            };
            self.server.respond(request, resp)?;
        }
        Ok(())
    }
}

impl ControlServer {
    /// ENGAGE / DISENGAGE: the request goes to the graph's fri-bridge (the process whose
    /// program is fri-bridge), which must be running.
    fn engage(&self, sup: &Sup, req: &ControlRequest) -> Result<String, Error> {
        let bridge = sup
            .slots()
            .iter()
            .find(|s| s.binary().file_name().is_some_and(|f| f == "fri-bridge"))
            .ok_or("this graph has no fri-bridge")?;
        if !bridge.running() {
            return Err(format!("{} is not running", bridge.name()).into());
        }
        let engage = req.command == command::ENGAGE;
        let ramp_s = if req.ramp_s.is_finite() {
            req.ramp_s
        } else {
            0.0
        };
        self.bridge.connect_now()?;
        self.bridge.send(BridgeCommand {
            command: if engage {
                bridge_command::ENGAGE
            } else {
                bridge_command::DISENGAGE
            },
            ramp_s,
            ..Default::default()
        })?;
        let ramp = if ramp_s > 0.0 {
            format!("{ramp_s} s")
        } else {
            "its configured ramp".into()
        };
        Ok(format!(
            "{} asked to {} over {ramp}",
            bridge.name(),
            command::name(req.command)
        ))
    }
}

/// A response with a message only.
fn reply(ok: bool, message: &str) -> ControlResponse {
    let mut r = ControlResponse {
        ok: ok as u64,
        supervisor_pid: std::process::id() as u64,
        ..Default::default()
    };
    put_text(&mut r.message, message);
    r
}

/// STATUS: the graph's processes, then other heartbeat senders heard within a second
/// (the supervisor itself, tools).
fn status(sup: &Sup) -> ControlResponse {
    let mut resp = ControlResponse {
        ok: 1,
        supervisor_pid: std::process::id() as u64,
        ..Default::default()
    };
    let mut records: Vec<ProcessRecord> = sup.slots().iter().map(record).collect();
    let own: Vec<u64> = sup.slots().iter().map(Slot::pid).collect();
    let mut others: Vec<_> = sup
        .heard()
        .filter(|(hb, at)| {
            !own.contains(&hb.pid) && at.elapsed() < Duration::from_secs(1) && alive(hb.pid)
        })
        .collect();
    others.sort_by_key(|(hb, _)| (hb.name(), hb.pid));
    for (hb, at) in others {
        let mut r = ProcessRecord {
            pid: hb.pid,
            health: health::ALIVE,
            uptime_ns: hb.uptime_ns,
            heartbeat: *hb,
            heartbeat_age_ns: at.elapsed().as_nanos() as u64,
            ..Default::default()
        };
        r.name = hb.name;
        records.push(r);
    }
    records.truncate(MAX_RECORDS);
    resp.n_processes = records.len() as u64;
    resp.processes[..records.len()].copy_from_slice(&records);
    resp
}

/// One slot in a STATUS answer.
fn record(s: &Slot) -> ProcessRecord {
    let mut r = ProcessRecord::default();
    put_text(&mut r.name, s.name());
    r.pid = s.pid();
    r.health = s.health();
    r.restarts = s.restarts();
    if let Some(up) = s.uptime() {
        r.uptime_ns = up.as_nanos() as u64;
    }
    r.heartbeat_age_ns = u64::MAX;
    if let Some((hb, at)) = s.heartbeat() {
        r.heartbeat = hb;
        r.heartbeat_age_ns = at.elapsed().as_nanos() as u64;
    }
    r.heartbeat.instance = s.instance().max(r.heartbeat.instance);
    put_text(&mut r.log, &s.log().display().to_string());
    let last = last_error_line(s.log()).unwrap_or_else(|| s.last_error().to_string());
    put_text(&mut r.last_error, &last);
    r
}

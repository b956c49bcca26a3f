//! The client end of the control channel, for the CLI's `status`, `restart`, `swap`,
//! `down` and `logs`: one request, one answer. Here rather than in the CLI because the
//! service, its messages and how long the server may take to answer are the server's
//! ([`crate::control`]); what the CLI prints of the answer is the CLI's.

use std::time::Duration;

use ipc_types::control::{ControlRequest, ControlResponse};
use ipc_types::services::CONTROL;
use teleimp_runtime::Context;

use crate::error::Error;

/// How long a short request (status, logs, down) waits: the supervisor answers between
/// two of its rounds, or after a swap in progress (at most `graph.swap_timeout_s` plus the
/// handover).
pub const SHORT_REQUEST: Duration = Duration::from_secs(15);
/// How long a restart may take: the stop timeout and the start.
pub const RESTART_REQUEST: Duration = Duration::from_secs(30);
/// How long a swap may take: the warm-up (`graph.swap_timeout_s`), the handover and the
/// old instance's stop.
pub const SWAP_REQUEST: Duration = Duration::from_secs(60);

/// Sends `req` to the supervisor of `ctx`'s graph and returns its answer (None if no
/// supervisor runs).
pub fn request(
    ctx: &Context,
    req: ControlRequest,
    timeout: Duration,
) -> Result<Option<ControlResponse>, Error> {
    let client = ctx.client::<ControlRequest, ControlResponse>(&CONTROL)?;
    if client.servers() == 0 {
        return Ok(None);
    }
    Ok(Some(client.request(req, timeout)?))
}

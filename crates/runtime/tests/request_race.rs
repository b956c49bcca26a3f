//! The control channel's request/response against a server that answers and at once drops
//! the request (as the supervisor does): the client must take the answer even when the
//! server is gone from the request by the time it looks. Before the fix a client that read
//! "nothing yet" and then "disconnected" reported "the server went away" with the answer
//! already in its buffer (seen once under load as a failed `teleimp status`).

use std::time::Duration;

use ipc_types::control::{ControlRequest, ControlResponse};
use ipc_types::services::CONTROL;
use teleimp_runtime::{iceoryx_config, release_domain, Context};

#[test]
fn every_answer_is_taken_even_when_the_server_has_dropped_the_request() {
    let prefix = format!("t{}reqrace", std::process::id());
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop_server = stop.clone();
    let (ready, is_ready) = std::sync::mpsc::channel();
    let server_prefix = prefix.clone();
    let answering = std::thread::spawn(move || {
        let ctx = Context::without_signal_handler("race-server", &server_prefix).unwrap();
        let server = ctx
            .server::<ControlRequest, ControlResponse>(&CONTROL)
            .unwrap();
        ready.send(()).unwrap();
        while !stop_server.load(std::sync::atomic::Ordering::Relaxed) {
            match server.receive().unwrap() {
                Some(r) => server.respond(r, ControlResponse::default()).unwrap(),
                None => std::thread::yield_now(),
            }
        }
    });
    is_ready.recv().unwrap();
    let client_ctx = Context::without_signal_handler("race-client", &prefix).unwrap();
    let client = client_ctx
        .client::<ControlRequest, ControlResponse>(&CONTROL)
        .unwrap();
    let mut failures = Vec::new();
    for _ in 0..20_000 {
        if let Err(e) = client.request(ControlRequest::default(), Duration::from_secs(5)) {
            failures.push(e.to_string());
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    answering.join().unwrap();
    assert!(
        failures.is_empty(),
        "{} of 20000 failed: {:?}",
        failures.len(),
        &failures[..failures.len().min(3)]
    );
    drop((client, client_ctx));
    release_domain(&iceoryx_config(&prefix).unwrap()).unwrap();
}

//! The integration tests that start real processes: one binary (one link) with a module
//! per area. Each test uses its own service-name prefix and its own loopback ports, so
//! the tests run in parallel; `common` holds the shared harness.

mod common;

mod acquisition_live;
mod adversarial;
mod calibrate_cli;
mod devices_live;
mod engage_live;
mod estimate_cli;
mod estimator_live;
mod experiment_cli;
mod fri_bad_input;
mod fri_modes;
mod fri_peer_live;
mod fri_recovery;
mod graph_errors;
mod graph_up;
mod hot_swap;
mod latency_instruments;
mod model_cli;
mod netft_live;
mod record_live;
mod rerun_live;
mod sensing_live;
mod solvers_live;
mod supervisor_critical;
mod supervisor_health;
mod supervisor_lock;
mod two_sites_live;
mod viz_live;

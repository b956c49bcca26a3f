//! A bad graph file is refused before anything starts, with the file and the key named.

use crate::common;

use std::time::Duration;

use common::*;

fn up_fails(text: &str, tag: &str) -> String {
    let prefix = unique_prefix(tag);
    let tmp = TempDir::new(&prefix);
    let path = tmp.0.join("bad.toml");
    std::fs::write(&path, text).unwrap();
    let out = teleimp(&prefix, &["up", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!stdout.contains("pid"), "something was started:\n{stdout}");
    // Nothing of this graph is sending heartbeats, and nothing of it is on disk.
    let mut obs = Observer::new(&prefix);
    std::thread::sleep(Duration::from_millis(250));
    obs.poll();
    assert!(
        obs.latest.is_empty(),
        "heartbeats seen: {:?}",
        obs.latest.keys()
    );
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        stderr.contains(path.to_str().unwrap()),
        "file not named: {stderr}"
    );
    stderr
}

#[test]
fn unknown_key_is_named() {
    let text = format!(
        "[[process]]\nname = \"fri-bridge\"\nbinary = \"{FRI_BRIDGE}\"\n\n[[process]]\nname = \
         \"robot-sim\"\nbinary = \"{ROBOT_SIM}\"\nrestrat = \"always\"\n"
    );
    let e = up_fails(&text, "key");
    assert!(
        e.contains(":8: key 'process[1].restrat': unknown field `restrat`"),
        "{e}"
    );
}

#[test]
fn missing_binary_is_named() {
    let text = format!(
        "[[process]]\nname = \"fri-bridge\"\nbinary = \"{FRI_BRIDGE}\"\n\n[[process]]\nname = \
         \"robot-sim\"\nbinary = \"robot-sim-that-does-not-exist\"\n"
    );
    let e = up_fails(&text, "bin");
    assert!(e.contains("key 'process[1].binary'"), "{e}");
    assert!(e.contains("robot-sim-that-does-not-exist"), "{e}");
}

#[test]
fn bad_value_and_syntax_are_named() {
    let e = up_fails(
        &format!(
            "[graph]\nstartup_timeout_s = -1.0\n[[process]]\nname = \"a\"\nbinary = \
         \"{FRI_BRIDGE}\"\n"
        ),
        "val",
    );
    assert!(e.contains("key 'graph.startup_timeout_s'"), "{e}");
    let e = up_fails("[[process]\nname = 1\n", "syn");
    assert!(e.contains("bad.toml:1"), "{e}");
}

#[test]
fn a_process_that_dies_at_start_stops_the_graph() {
    // robot-sim refuses its config: the graph must not come up, and the bridge that was
    // already started must be stopped again.
    let prefix = unique_prefix("die");
    let tmp = TempDir::new(&prefix);
    let bad_cfg = tmp.0.join("sim.toml");
    std::fs::write(&bad_cfg, "period_s = 5.0\n").unwrap();
    let port = free_udp_port();
    let graph = tmp.0.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            "[[process]]\nname = \"fri-bridge\"\nbinary = \"{FRI_BRIDGE}\"\nargs = [\"--bind\", \"127.0.0.1:{port}\"]\n\n\
             [[process]]\nname = \"robot-sim\"\nbinary = \"{ROBOT_SIM}\"\nargs = [\"--config\", \
              \"sim.toml\"]\n"
        ),
    )
    .unwrap();
    let out = teleimp(&prefix, &["up", graph.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("robot-sim exit 1 before its first heartbeat"),
        "{stderr}"
    );
    assert!(
        stderr.contains("key 'period_s'"),
        "robot-sim's reason not shown: {stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("stopped fri-bridge"), "{stdout}");
    assert_eq!(
        leftover_iceoryx_files(&prefix),
        Vec::<std::path::PathBuf>::new()
    );
}

#[test]
fn every_shipped_graph_checks() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/graphs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        // A link file (two_sites.link.toml) is no graph: the graphs that name it check it.
        let link_file = path.to_string_lossy().ends_with(".link.toml");
        if path.extension().is_some_and(|e| e == "toml") && !link_file {
            let out = teleimp("check", &["up", "--check", path.to_str().unwrap()]);
            assert!(out.status.success(), "{}", path.display());
            n += 1;
        }
    }
    assert!(n >= 2);
    // And the embedded default.
    assert!(teleimp("check", &["up", "--check"]).status.success());
}

#[test]
fn a_graph_of_two_sites_is_checked_with_its_link_file() {
    let link = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/graphs/two_sites.link.toml")
        .display()
        .to_string();
    let emg = format!("[[process]]\nname = \"emg-acquisition\"\nbinary = \"{EMG_ACQUISITION}\"\n");
    let link_process = format!(
        "[[process]]\nname = \"link\"\nbinary = \"{SITE_LINK}\"\nargs = [\"--listen\", \
         \"tcp/127.0.0.1:7447\"]\n"
    );
    for (graph, key, says) in [
        // A link without the graph's site.
        (
            format!("[graph]\nlink = \"{link}\"\n{emg}{link_process}"),
            "graph.site",
            "operator or robot",
        ),
        // A site the link file does not know.
        (
            format!("[graph]\nsite = \"lab\"\nlink = \"{link}\"\n{emg}{link_process}"),
            "graph.site",
            "'lab' is not a site",
        ),
        // A link file but no process to carry it.
        (
            format!("[graph]\nsite = \"operator\"\nlink = \"{link}\"\n{emg}"),
            "process",
            "no process runs site-link",
        ),
        // site-link without a link file.
        (
            format!("[graph]\nsite = \"operator\"\n{emg}{link_process}"),
            "process[1]",
            "needs [graph] link",
        ),
        // A link file that is not there.
        (
            format!(
                "[graph]\nsite = \"operator\"\nlink = \"nowhere.link.toml\"\n{emg}{link_process}"
            ),
            "graph.link",
            "nowhere.link.toml",
        ),
    ] {
        let stderr = up_fails(&graph, "site");
        assert!(stderr.contains(key), "key {key} not named: {stderr}");
        assert!(stderr.contains(says), "'{says}' not said: {stderr}");
    }
}

#[test]
fn the_real_robot_graph_checks_and_prints_its_bring_up_checklist() {
    let graph = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/graphs/lwr4.toml");
    let out = teleimp("lwr4check", &["up", "--check", graph.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("bring-up checklist:"), "{stdout}");
    assert!(stdout.contains("   1. FRI network"), "{stdout}");
    assert!(stdout.contains("teleimp engage"), "{stdout}");
    // No robot-sim; the bridge disengaged, on the FRI network only with --allow-remote.
    assert!(!stdout.contains("robot-sim"), "{stdout}");
    let bridge = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("fri-bridge"))
        .unwrap();
    for arg in [
        "--start disengaged",
        "--allow-remote",
        "--robot 192.168.0.20",
    ] {
        assert!(bridge.contains(arg), "{bridge}");
    }
}

#[test]
fn fri_bridge_refuses_a_non_loopback_address_without_allow_remote() {
    let prefix = unique_prefix("remoteaddr");
    let out = std::process::Command::new(FRI_BRIDGE)
        .args(["--bind", "192.168.0.100:49938", "--robot", "192.168.0.20"])
        .env(ipc_types::services::PREFIX_ENV, &prefix)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("key 'bind'") && stderr.contains("--allow-remote"),
        "{stderr}"
    );
    let out = std::process::Command::new(FRI_BRIDGE)
        .args(["--bind", "127.0.0.1:0", "--robot", "192.168.0.20"])
        .env(ipc_types::services::PREFIX_ENV, &prefix)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("key 'robot'"), "{stderr}");
}

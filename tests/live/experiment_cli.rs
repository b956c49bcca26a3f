//! `teleimp experiment`: the paper's experiments, deterministic, against an independent
//! reference.

use crate::common;

use std::path::Path;
use std::process::Command;

use common::{TempDir, TELEIMP};

/// Runs `teleimp experiment ARGS --out DIR` and returns DIR's report.json.
fn run(args: &[&str], out: &Path) -> serde_json::Value {
    let o = Command::new(TELEIMP)
        .arg("experiment")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("report.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn f(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut v = v;
    for k in path {
        v = &v[*k];
    }
    v.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {v}"))
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    serde_json::from_value(v.clone()).unwrap()
}

/// Acceptance of experiment 1 with the default CHOICES: C_g falls by >= 20 % from A to B
/// and B is within 1 % of the basin minimum that Pinocchio's own self-motion trace reaches
/// from A (tests/fixtures/paper1_self_motion.json, tools/pinocchio-reference); the stiffness
/// error (eq. 15's norm) of CMS-CDS at C is >= 10 % below CMS alone, C is within 1 % of the
/// local minimum along its self-motion (Pinocchio), and the error never rises once xi = 1.
#[test]
fn experiment_1_meets_the_paper_against_pinocchio() {
    let dir = TempDir::new("paper1");
    let r = run(&["paper-1"], &dir.0);
    let e1 = &r["experiment_1"];
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("../fixtures/paper1_self_motion.json")).unwrap();
    let inputs = &fixture["inputs"];
    for k in ["posture_a", "posture_b", "posture_c", "k_s"] {
        let (ours, theirs) = (floats(&e1[k]), floats(&inputs[k]));
        for (a, b) in ours.iter().zip(&theirs) {
            assert!(
                (a - b).abs() < 1e-9,
                "{k} of this run {ours:?} is not the fixture's {theirs:?}: regenerate it \
                 (tools/pinocchio-reference/make_self_motion.sh DIR/report.json)"
            );
        }
    }
    assert_eq!(r["choices"]["w"], inputs["w"]);
    assert_eq!(r["choices"]["k_h"], inputs["k_h"]);

    let reduction = f(&r, &["c_g_reduction_percent"]);
    assert!(reduction >= 20.0, "C_g reduction {reduction} %");
    let (c_g_b, basin) = (f(e1, &["c_g_b"]), f(&fixture, &["c_g_basin_min"]));
    assert!(
        (f(e1, &["c_g_a"]) - f(&fixture, &["c_g_a"])).abs() < 1e-9 * basin,
        "C_g(A) differs from Pinocchio's"
    );
    assert!(
        c_g_b <= 1.01 * basin,
        "C_g(B) {c_g_b} vs basin minimum {basin}"
    );

    let s_red = f(&r, &["stiffness_error_reduction_percent"]);
    assert!(s_red >= 10.0, "stiffness error reduction {s_red} %");
    let (e_c, e_min) = (
        f(e1, &["cms_cds_c", "printed"]),
        f(&fixture, &["stiffness", "e_local_min"]),
    );
    assert!(
        e_c <= 1.01 * e_min,
        "error at C {e_c} vs local minimum {e_min}"
    );
    let rise = f(e1, &["stiffness_error_max_rise_after_switch"]);
    assert!(
        rise <= 1e-9 * e_c,
        "the error rose by {rise} after the switch"
    );
    assert_eq!(e1["inside_limits"], true);
    assert!(f(e1, &["switch_done_s"]) > f(&r, &["choices", "press_start_s"]));
}

/// Experiment 2: the Cartesian baseline realises K_h (SEI < 0.01 on every axis), CMS-CDS
/// tracks it better than CMS alone on average (the per-axis SEI is reported, not asserted:
/// with the default operator CMS-CDS trades y for x), the forces of Cartesian and CMS-CDS
/// differ by at most 20 % of the peak in RMS over the run, and pushing the simulated robot
/// confirms the realised stiffness both are computed with.
#[test]
fn experiment_2_compares_the_three_controllers() {
    let dir = TempDir::new("paper2");
    let r = run(&["paper-2"], &dir.0);
    for axis in ["x", "y", "z", "mean"] {
        let s = f(&r, &["sei", "cartesian", axis]);
        assert!(s < 0.01, "SEI of the Cartesian baseline on {axis}: {s}");
    }
    let (cds, only) = (
        f(&r, &["sei", "cms_cds", "mean"]),
        f(&r, &["sei", "cms_only", "mean"]),
    );
    assert!(cds < only, "mean SEI: CMS-CDS {cds} vs CMS only {only}");
    let rms = f(&r, &["force_rms_difference_percent_of_peak"]);
    assert!(rms <= 20.0, "force RMS difference {rms} % of the peak");
    // In free motion the whole graph sends q_e: k_cms is CMS alone's fit at that posture
    // (fitted as if q_c's self-motion were executed, it was 70 % off).
    let off = f(
        &r,
        &["experiment_2", "graph_free_motion_k_cms_off_fit_percent"],
    );
    assert!(off < 3.0, "k_cms {off} % off the CMS fit in free motion");
    assert!(
        f(&r, &["experiment_2", "peak_force_cartesian_n"]) > 2.0,
        "no contact"
    );
    for p in ["probe_joint_stiffness", "probe_cartesian"] {
        let d = f(&r, &["experiment_2", p, "relative_difference"]);
        assert!(d < 0.05, "{p}: measured {d} off the computed stiffness");
    }
    for n in ["fig4.svg", "fig5.svg"] {
        assert!(dir.0.join(n).exists(), "{n}");
    }
}

/// Two runs with the same options write the same bytes; another option writes others.
#[test]
fn the_same_options_write_the_same_files() {
    let (a, b, c) = (
        TempDir::new("paper_a"),
        TempDir::new("paper_b"),
        TempDir::new("paper_c"),
    );
    run(&["paper"], &a.0);
    run(&["paper"], &b.0);
    let mut names: Vec<_> = std::fs::read_dir(&a.0)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    for n in [
        "report.json",
        "report.md",
        "fig2.svg",
        "fig3.svg",
        "fig4.svg",
        "fig5.svg",
    ] {
        assert!(names.iter().any(|x| x == n), "{n} missing: {names:?}");
    }
    for n in &names {
        let (x, y) = (
            std::fs::read(a.0.join(n)).unwrap(),
            std::fs::read(b.0.join(n)).unwrap(),
        );
        assert!(x == y, "{n:?} differs between two runs");
    }
    run(&["paper-1", "--swivel", "2.7"], &c.0);
    let (x, y) = (
        std::fs::read(a.0.join("report.json")).unwrap(),
        std::fs::read(c.0.join("report.json")).unwrap(),
    );
    assert!(x != y, "--swivel changed nothing");
}

#[test]
fn bad_arguments_are_refused() {
    let dir = TempDir::new("paper_bad");
    let out = dir.0.to_str().unwrap();
    for args in [
        vec!["paper-1", "--out", out, "--seconds", "0"],
        vec!["paper-1", "--out", out, "--swivel", "9"],
        vec!["paper-1", "--out", out, "--alpha=-1"],
        vec!["paper-1", "--out", out, "--f-c", "0"],
        vec!["sensitivity", "--out", out, "--operators", "2"],
    ] {
        let o = Command::new(TELEIMP)
            .arg("experiment")
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?}");
        assert!(err.starts_with("teleimp: --"), "{args:?}: {err}");
    }
    // An unknown W is refused by the argument parser, naming the value and the choices.
    let o = Command::new(TELEIMP)
        .args(["experiment", "paper-1", "--out", out, "--w", "euclid"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("'euclid'")
            && err.contains("identity")
            && err.contains("inverse-torque-squared"),
        "{err}"
    );
}

/// `experiment sensitivity` (small sweeps): min-effort never raises C_g from any start, and
/// C_g along the self-motion at the task pose spans what Pinocchio's independent trace of
/// the same loop found (W = I, no payload: minimum 951.08 inside the limits).
#[test]
fn sensitivity_sweeps_and_the_self_motion_against_pinocchio() {
    let dir = TempDir::new("sensitivity");
    let o = Command::new(TELEIMP)
        .args([
            "experiment",
            "sensitivity",
            "--starts",
            "10",
            "--k-h",
            "10",
            "--operators",
            "5",
            "--out",
        ])
        .arg(&dir.0)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.0.join("sensitivity.json")).unwrap())
            .unwrap();
    let sets = r["c_g_over_starts"].as_array().unwrap();
    assert_eq!(sets.len(), 6, "2 W x 3 payloads");
    for s in sets {
        let red = floats(&s["reductions_percent"]);
        assert_eq!(red.len(), 10);
        assert!(red.iter().all(|v| *v > -1e-6 && *v < 100.0), "{red:?}");
    }
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("../fixtures/paper1_self_motion.json")).unwrap();
    let p = &r["c_g_against_swivel"][0];
    assert_eq!(
        (p["w"].as_str(), p["payload_kg"].as_f64()),
        (Some("identity"), Some(0.0))
    );
    let c_g = floats(&p["c_g"]);
    let inside: Vec<bool> = serde_json::from_value(p["inside_limits"].clone()).unwrap();
    let lowest = c_g
        .iter()
        .zip(&inside)
        .filter(|(_, ok)| **ok)
        .map(|(c, _)| *c)
        .fold(f64::INFINITY, f64::min);
    let theirs = f(&fixture, &["loop", "c_g_min"]);
    assert!(
        lowest >= theirs - 1e-6 && lowest <= theirs * 1.001,
        "{lowest} vs Pinocchio's {theirs}"
    );
    let sweeps = r["cms_cds_over_k_h"].as_array().unwrap();
    assert_eq!(sweeps.len(), 2);
    for s in sweeps {
        assert_eq!(s["cases"].as_array().unwrap().len(), 10);
    }
    // Experiment 2 once per operator: seeds 1..=5, each SEI a real index (a share in 0..1
    // per axis, consistent with the cases).
    let sei = &r["sei_over_operators"];
    let cases = sei["cases"].as_array().unwrap();
    let seeds: Vec<u64> = cases
        .iter()
        .map(|k| k["operator_seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [1, 2, 3, 4, 5]);
    for (a, share) in floats(&sei["share_cms_cds_lower"]).iter().enumerate() {
        let lower = cases
            .iter()
            .filter(|k| floats(&k["cms_cds"])[a] < floats(&k["cms_only"])[a])
            .count();
        assert_eq!(*share, lower as f64 / 5.0, "axis {a}");
    }
    // The paper's claim on the mean holds for each of them (on y it holds for about half
    // of 30 operators: one null-space DoF trades the axes against each other).
    assert_eq!(floats(&sei["share_cms_cds_lower"])[3], 1.0, "mean SEI");
    assert!(cases.iter().all(|k| floats(&k["cms_cds"])
        .iter()
        .chain(&floats(&k["cms_only"]))
        .all(|v| *v > 0.0)));
    assert!(dir.0.join("fig_sensitivity.svg").exists());
}

/// `experiment relaxed`: both tasks run in the same scenario and are reported side by side
/// (no threshold: the figure is the result); the 5-DoF task's commands stay inside the
/// joint limits and its stiffness error never rises once the switch has handed over.
#[test]
fn the_relaxed_task_is_reported_next_to_the_paper_task() {
    let dir = TempDir::new("relaxed");
    let r = run(&["relaxed"], &dir.0);
    for k in [
        "c_g_reduction_percent",
        "stiffness_error_reduction_percent",
        "relaxed_c_g_reduction_percent",
        "relaxed_stiffness_error_reduction_percent",
    ] {
        assert!(f(&r, &[k]).is_finite(), "{k}");
    }
    let relaxed = &r["experiment_1_relaxed"];
    assert_eq!(relaxed["inside_limits"], true);
    let e_c = f(relaxed, &["cms_cds_c", "printed"]);
    let rise = f(relaxed, &["stiffness_error_max_rise_after_switch"]);
    assert!(rise <= 1e-9 * e_c, "the error rose by {rise}");
    // The wider null space moved what the paper's task cannot: joint 7 (the spin about the
    // peg's axis) differs at B.
    let (b1, b2) = (
        floats(&r["experiment_1"]["posture_b"]),
        floats(&relaxed["posture_b"]),
    );
    assert!((b1[6] - b2[6]).abs() > 0.1, "{b1:?} vs {b2:?}");
    assert!(dir.0.join("fig_relaxed.svg").exists());
}

//! `teleimp experiment`: deterministic, and its figures keep the controllers' promises.

use crate::common;

use std::process::Command;

use common::TELEIMP;

fn run(args: &[&str]) -> serde_json::Value {
    let out = Command::new(TELEIMP)
        .arg("experiment")
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn min_effort_and_cms_cds_figures() {
    let a = run(&["cms-cds", "--seconds", "8"]);
    let b = run(&["cms-cds", "--seconds", "8"]);
    assert_eq!(a, b, "the experiment is not deterministic");
    let me = &a["min_effort"];
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    println!("{a}");
    assert!(f(me, "c_g_b") < f(me, "c_g_a"));
    assert!(f(me, "reduction_percent") > 5.0);
    assert!(f(me, "flange_drift_m") < 1e-4 && f(me, "flange_drift_rad") < 1e-3);
    assert!(f(&a, "error_cms_cds") < f(&a, "error_cms_only"));
    assert!(f(&a, "k_cms_cds") > 0.0);
    assert!(f(&a, "flange_drift_m") < 1e-4 && f(&a, "flange_drift_rad") < 1e-3);
    let only = run(&["min-effort", "--seconds", "8"]);
    assert_eq!(&only, me);
}

/// With eq. 15's norm as printed (unweighted), CMS-CDS takes the self-motion far enough to
/// reach a joint limit's margin; it reduces the error by over 10 % against CMS only and
/// posture C stays inside every joint limit.
#[test]
fn cms_cds_with_the_printed_norm_stays_inside_the_joint_limits() {
    let r = run(&["cms-cds", "--norm", "printed"]);
    println!("{r}");
    assert_eq!(r["norm"], "printed");
    let f = |k: &str| r[k].as_f64().unwrap();
    assert!(f("reduction_percent") > 10.0, "{}", f("reduction_percent"));
    let model = teleimp_robot_model::lwr4plus();
    let c: Vec<f64> = serde_json::from_value(r["posture_c"].clone()).unwrap();
    for (i, q) in c.iter().enumerate() {
        let j = &model.joints[i];
        assert!(*q > j.lower && *q < j.upper, "joint {}: {q}", i + 1);
    }
    assert!(f("flange_drift_m") < 1e-4 && f("flange_drift_rad") < 1e-3);
}

#[test]
fn bad_arguments_are_refused() {
    for args in [
        ["min-effort", "--seconds", "0"],
        ["min-effort", "--swivel", "9"],
        ["cms-cds", "--alpha=-1", "--json"],
    ] {
        let out = Command::new(TELEIMP)
            .arg("experiment")
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).starts_with("teleimp: "),
            "{args:?}"
        );
    }
    // An unknown norm is refused by the argument parser, naming the value and the choices.
    let out = Command::new(TELEIMP)
        .args(["experiment", "cms-cds", "--norm", "euclid"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("'euclid'") && err.contains("weighted") && err.contains("printed"),
        "{err}"
    );
}

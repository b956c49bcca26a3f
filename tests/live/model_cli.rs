//! `teleimp model`: the numbers it prints are Pinocchio's (tests/fixtures/lwr4plus_pinocchio.json)
//! and the library's, and bad input is refused with the offending value named.

use crate::common;

use nalgebra::{SMatrix, SVector, Vector3};
use serde::Deserialize;
use serde_json::Value;
use teleimp_robot_model::{
    forward_kinematics, gravity_derivative, LwrData, LwrModel, Payload, LWR_URDF,
};

use common::{run_teleimp, unique_prefix, TempDir};

const FIXTURE: &str = include_str!("../fixtures/lwr4plus_pinocchio.json");
const TOL: f64 = 1e-9;

#[derive(Deserialize)]
struct Fixture {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct PayloadJson {
    mass: f64,
    com: [f64; 3],
}

#[derive(Deserialize)]
struct Case {
    q: [f64; 7],
    payload: PayloadJson,
    flange_pose: [[f64; 4]; 4],
    jacobian: [[f64; 7]; 6],
    jacobian_link4: [[f64; 7]; 6],
    gravity_torque: [f64; 7],
    mass_matrix: [[f64; 7]; 7],
}

fn cases() -> Vec<Case> {
    serde_json::from_str::<Fixture>(FIXTURE).unwrap().cases
}

/// `teleimp model ARGS --json`, parsed.
fn model_json(args: &[&str]) -> Value {
    let mut all = vec!["model", "--json"];
    all.extend_from_slice(args);
    let out = run_teleimp(&all);
    assert!(out.status.success(), "teleimp model {args:?} failed");
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// The comma-separated list the CLI takes; `{}` of an f64 round-trips exactly.
fn list(v: &[f64]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

fn matrix<const R: usize, const C: usize>(v: &Value) -> SMatrix<f64, R, C> {
    let rows = v.as_array().expect("an array of rows");
    assert_eq!(rows.len(), R, "rows of {v}");
    SMatrix::from_fn(|r, c| {
        let row = rows[r].as_array().expect("a row");
        assert_eq!(row.len(), C, "columns of {v}");
        row[c].as_f64().expect("a number")
    })
}

fn vector<const N: usize>(v: &Value) -> SVector<f64, N> {
    let a = v.as_array().expect("an array");
    assert_eq!(a.len(), N, "length of {v}");
    SVector::from_fn(|i, _| a[i].as_f64().expect("a number"))
}

fn rows<const R: usize, const C: usize>(m: &[[f64; C]; R]) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|r, c| m[r][c])
}

fn close<const R: usize, const C: usize>(
    what: &str,
    ours: &SMatrix<f64, R, C>,
    theirs: &SMatrix<f64, R, C>,
    tol: f64,
) {
    let err = (ours - theirs).amax();
    assert!(
        err < tol,
        "{what} differs by {err:e}\nteleimp model {ours}\nexpected {theirs}"
    );
}

/// H from the library for the configuration and payload the CLI reported.
fn library_h(q: &SVector<f64, 7>, payload: Payload) -> SMatrix<f64, 7, 7> {
    let mut model = LwrModel::from_urdf_str(LWR_URDF, None).unwrap();
    model.set_payload(payload);
    let mut d = LwrData::default();
    forward_kinematics(&model, &mut d, q);
    gravity_derivative(&model, &d)
}

fn payload_of(v: &Value) -> Payload {
    Payload {
        mass: v["mass"].as_f64().unwrap(),
        com: vector::<3>(&v["com"]),
    }
}

/// pose, jacobian (of `tip`), tau_g and M against the fixture case; H against the library.
fn check_case(what: &str, out: &Value, c: &Case, link4: bool) {
    let q: SVector<f64, 7> = vector(&out["q"]);
    close(
        &format!("{what}: q"),
        &q,
        &SVector::from(c.q),
        f64::MIN_POSITIVE,
    );
    let payload = payload_of(&out["payload"]);
    assert_eq!(payload.mass, c.payload.mass, "{what}: payload mass");
    assert_eq!(
        payload.com,
        Vector3::from(c.payload.com),
        "{what}: payload com"
    );
    let jacobian = if link4 {
        &c.jacobian_link4
    } else {
        close(
            &format!("{what}: flange pose"),
            &matrix::<4, 4>(&out["pose"]),
            &rows(&c.flange_pose),
            TOL,
        );
        &c.jacobian
    };
    close(
        &format!("{what}: jacobian"),
        &matrix::<6, 7>(&out["jacobian"]),
        &rows(jacobian),
        TOL,
    );
    close(
        &format!("{what}: tau_g"),
        &vector::<7>(&out["tau_g"]),
        &SVector::from(c.gravity_torque),
        TOL,
    );
    close(
        &format!("{what}: M"),
        &matrix::<7, 7>(&out["M"]),
        &rows(&c.mass_matrix),
        TOL,
    );
    close(
        &format!("{what}: H"),
        &matrix::<7, 7>(&out["H"]),
        &library_h(&q, payload),
        1e-12,
    );
}

#[test]
fn json_matches_pinocchio_and_the_library() {
    let cases = cases();
    // Two payloads (the default, and 2.5 kg off-axis) and none.
    for i in [2, 14, 25] {
        let c = &cases[i];
        let p = &c.payload;
        let payload = list(&[p.mass, p.com[0], p.com[1], p.com[2]]);
        let payload = if p.mass > 0.0 {
            payload.as_str()
        } else {
            "0,0,0,0"
        };
        // `--q VALUE` with a leading minus sign must work as well as `--q=VALUE`.
        let q = list(&c.q);
        let out = model_json(&["--q", &q, "--payload", payload]);
        assert_eq!(
            out["urdf"], "embedded configs/robot/kuka_lwr4plus.urdf",
            "case {i}"
        );
        assert_eq!(out["tip"], "lwr_flange_link", "case {i}");
        check_case(&format!("case {i}"), &out, c, false);
    }
}

#[test]
fn default_payload_user_urdf_and_tip() {
    let cases = cases();
    // The shipped URDF carries teleimp's default payload (case 14: 1 kg at 0.06 m).
    let c = &cases[14];
    assert_eq!(c.payload.mass, 1.0);
    let out = model_json(&[&format!("--q={}", list(&c.q))]);
    check_case("shipped URDF, default payload", &out, c, false);

    // A user URDF carries none (case 2 has none); `urdf` names the file.
    let tmp = TempDir::new(&unique_prefix("model"));
    let path = tmp.0.join("lwr.urdf");
    std::fs::write(&path, LWR_URDF).unwrap();
    let path = path.to_str().unwrap();
    let c = &cases[2];
    assert_eq!(c.payload.mass, 0.0);
    let q = format!("--q={}", list(&c.q));
    let out = model_json(&["--urdf", path, &q]);
    assert_eq!(out["urdf"], path);
    check_case("--urdf, no payload", &out, c, false);

    // Any frame of the chain: the link-4 Jacobian.
    let out = model_json(&["--urdf", path, &q, "--tip", "lwr_4_link"]);
    assert_eq!(out["tip"], "lwr_4_link");
    check_case("--tip lwr_4_link", &out, c, true);
}

#[test]
fn human_output_has_the_tables() {
    let out = run_teleimp(&["model", "--q=0.1,0.5,-0.2,-1.2,0.3,0.8,0"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "embedded configs/robot/kuka_lwr4plus.urdf",
        "payload  1 kg at [0, 0, 0.06] m in the flange frame",
        "tau_g [Nm]",
        "lwr_7_joint",
        "pose of 'lwr_flange_link'",
        "jacobian of 'lwr_flange_link'",
        "H = d tau_g / dq [Nm/rad]",
        "mass matrix [kg m^2]",
    ] {
        assert!(text.contains(needle), "no '{needle}' in\n{text}");
    }
}

/// `teleimp model ARGS` fails with one `teleimp: ...` line containing every needle.
fn fails(args: &[&str], needles: &[&str]) {
    let mut all = vec!["model"];
    all.extend_from_slice(args);
    let out = run_teleimp(&all);
    assert!(!out.status.success(), "teleimp {all:?} succeeded");
    assert!(out.stdout.is_empty(), "teleimp {all:?} printed a result");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.starts_with("teleimp: "), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "no '{n}' in: {stderr}");
    }
}

#[test]
fn bad_input_is_refused_and_named() {
    fails(&["--q=0,0,0,0,0,0"], &["exactly 7", "got 6"]);
    fails(
        &["--q=0,NaN,0,0,0,0,0"],
        &["joint 2", "NaN", "not a finite number"],
    );
    fails(
        &["--q=0,0,inf,0,0,0,0"],
        &["joint 3", "not a finite number"],
    );
    fails(&["--q=0,0,0,x,0,0,0"], &["joint 4", "'x' is not a number"]);
    fails(
        &["--q=0,2.5,0,0,0,0,0"],
        &[
            "joint 2 (lwr_2_joint)",
            "2.5 rad",
            "outside its limits",
            "120.00",
        ],
    );
    fails(&["--q=0,0,0,0,0,0,-2.97"], &["joint 7", "-2.97 rad"]);
    fails(
        &["--q=0,0,0,0,0,0,0", "--tip", "lwr_8_link"],
        &["lwr_8_link", "lwr_flange_link", "lwr_4_link"],
    );
    fails(
        &["--q=0,0,0,0,0,0,0", "--urdf", "/nonexistent/robot.urdf"],
        &["/nonexistent/robot.urdf"],
    );
    fails(
        &["--q=0,0,0,0,0,0,0", "--payload", "-1,0,0,0"],
        &["mass", "negative"],
    );
    fails(&["--q=0,0,0,0,0,0,0", "--payload", "1,0,0"], &["exactly 4"]);
}

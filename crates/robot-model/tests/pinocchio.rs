//! The model against Pinocchio, an independent implementation, on the shipped URDF:
//! tests/fixtures/lwr4plus_pinocchio.json, made by tools/pinocchio-reference/make_fixture.sh.

use nalgebra::{SMatrix, SVector, Vector3};
use serde::Deserialize;
use teleimp_robot_model::*;

#[derive(Deserialize)]
struct Fixture {
    gravity: [f64; 3],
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
    v: [f64; 7],
    a: [f64; 7],
    payload: PayloadJson,
    flange_pose: [[f64; 4]; 4],
    jacobian: [[f64; 7]; 6],
    jacobian_link4: [[f64; 7]; 6],
    gravity_torque: [f64; 7],
    mass_matrix: [[f64; 7]; 7],
    nonlinear_effects: [f64; 7],
    rnea: [f64; 7],
    com: [f64; 3],
    total_mass: f64,
}

const FIXTURE: &str = include_str!("../../../tests/fixtures/lwr4plus_pinocchio.json");
const TOL: f64 = 1e-9;

fn rows<const R: usize, const C: usize>(m: &[[f64; C]; R]) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|r, c| m[r][c])
}

fn close<const R: usize, const C: usize>(
    what: &str,
    i: usize,
    ours: &SMatrix<f64, R, C>,
    theirs: &SMatrix<f64, R, C>,
) {
    let err = (ours - theirs).amax();
    assert!(
        err < TOL,
        "case {i}: {what} differs by {err:e}\nours {ours}\npinocchio {theirs}"
    );
}

#[test]
fn model_matches_pinocchio_to_1e_9() {
    let fixture: Fixture = serde_json::from_str(FIXTURE).unwrap();
    assert!(fixture.cases.len() >= 20);
    let mut model = LwrModel::from_urdf_str(LWR_URDF, None).unwrap();
    assert_eq!(model.gravity, Vector3::from(fixture.gravity));
    let link4 = model.frame("lwr_4_link").unwrap();
    let mut with_payload = 0;
    for (i, c) in fixture.cases.iter().enumerate() {
        model.set_payload(Payload {
            mass: c.payload.mass,
            com: Vector3::from(c.payload.com),
        });
        with_payload += (c.payload.mass > 0.0) as usize;
        let q = SVector::<f64, 7>::from(c.q);
        let mut d = LwrData::default();
        forward_kinematics(&model, &mut d, &q);

        let pose = frame_pose(&model, &d, model.tip).to_homogeneous();
        close("flange pose", i, &pose, &rows(&c.flange_pose));
        close(
            "flange Jacobian",
            i,
            &frame_jacobian(&model, &d, model.tip),
            &rows(&c.jacobian),
        );
        close(
            "link-4 Jacobian",
            i,
            &frame_jacobian(&model, &d, link4),
            &rows(&c.jacobian_link4),
        );
        let tau_g = gravity_torque(&model, &d);
        close("tau_g", i, &tau_g, &SVector::from(c.gravity_torque));
        close("M (CRBA)", i, &crba(&model, &d), &rows(&c.mass_matrix));
        let v = SVector::from(c.v);
        close(
            "bias forces",
            i,
            &bias_forces(&model, &d, &v),
            &SVector::from(c.nonlinear_effects),
        );
        close(
            "RNEA",
            i,
            &rnea(&model, &d, &v, &SVector::from(c.a)),
            &SVector::from(c.rnea),
        );
        // Pinocchio's centre of mass leaves out the base link, which is fixed to the world.
        let (mass, com) = center_of_mass(&model, &d);
        let base = model.base_body.mass;
        assert!((mass - base - c.total_mass).abs() < TOL, "case {i}: mass");
        let moving = (com * mass - model.base_body.com * base) / (mass - base);
        close("centre of mass", i, &moving, &Vector3::from(c.com));
    }
    assert!(with_payload >= 10);
}

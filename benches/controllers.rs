//! One step of each controller on the shipped LWR model (the per-tick cost of the solver
//! processes): min-effort (target 10 us), CMS-CDS (target 30 us) and the per-joint law
//! (target 20 us), plus the soft switch.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use std::hint::black_box;
use teleimp_control::cms_cds::{cms_cds_step, CmsCdsParams, CmsCdsState, Desired};
use teleimp_control::min_effort::{min_effort_step, MinEffortParams};
use teleimp_control::per_joint::{per_joint_step, PerJointParams, PerJointState};
use teleimp_control::switch::{SoftSwitch, SwitchParams};
use teleimp_control::{At, V7};
use teleimp_robot_model::{forward_kinematics, frame_pose, lwr4plus, LwrData};

fn bench(c: &mut Criterion) {
    let model = lwr4plus();
    let mut d = LwrData::default();
    let q = V7::from([0.57, -0.62, -0.87, 1.45, 0.48, -1.29, -0.34]);
    forward_kinematics(&model, &mut d, &q);
    let x_d = frame_pose(&model, &d, model.tip);
    let me = MinEffortParams::for_model(&model);
    c.bench_function("min-effort step", |b| {
        b.iter(|| {
            min_effort_step(
                At::new(&model, &mut d, black_box(&q), &x_d, 0.001),
                &Vector6::zeros(),
                &me,
            )
        })
    });
    let r = Rotation3::from_euler_angles(0.3, -0.4, 0.7);
    let mut k_h = Matrix6::identity() * 20.0;
    k_h.fixed_view_mut::<3, 3>(0, 0).copy_from(
        &(r.matrix()
            * Matrix3::from_diagonal(&Vector3::new(900.0, 500.0, 1400.0))
            * r.matrix().transpose()),
    );
    let p = CmsCdsParams::default();
    let state = CmsCdsState::engage(&model, &mut d, &q, &k_h, &p).unwrap();
    c.bench_function("CMS-CDS step", |b| {
        b.iter(|| {
            let mut s = state;
            cms_cds_step(
                At::new(&model, &mut d, black_box(&q), &x_d, 0.001),
                &mut s,
                &Desired {
                    k_h: &k_h,
                    k_h_dot: &Matrix6::zeros(),
                    xi: 1.0,
                },
                &p,
            )
        })
    });
    let pj = PerJointParams::default();
    let start = state.joint_stiffness();
    let pj_state = PerJointState::engage(&model, &mut d, &q, &k_h, &start, &pj).unwrap();
    c.bench_function("per-joint step", |b| {
        b.iter(|| {
            let mut s = pj_state;
            per_joint_step(
                At::new(&model, &mut d, black_box(&q), &x_d, 0.001),
                &mut s,
                &k_h,
                &pj,
            )
        })
    });
    let mut sw = SoftSwitch::new(SwitchParams::default());
    c.bench_function("soft switch update", |b| {
        b.iter(|| sw.update(black_box(&Vector3::new(1.0, 2.0, 3.0))))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

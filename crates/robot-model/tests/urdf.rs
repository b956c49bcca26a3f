//! URDF loading: the shipped file, fixed-joint merging, and clear refusals.

use nalgebra::{SVector, Vector3};
use teleimp_robot_model::*;

fn two_link(extra: &str, tip_joint: &str) -> String {
    format!(
        r#"<robot name="t">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
  <link name="l1"><inertial><origin xyz="0.25 0 0"/><mass value="2"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>
  {tip_joint}
  {extra}
</robot>"#
    )
}

#[test]
fn shipped_urdf_has_the_joint_limits_the_robot_enforces() {
    // teleimp_fri::limits is what robot-sim enforces and fri-bridge keeps commands inside;
    // the model the solvers plan with must agree with it joint by joint.
    let m = LwrModel::from_urdf_str(LWR_URDF, None).unwrap();
    for (i, j) in m.joints.iter().enumerate() {
        let p = teleimp_fri::limits::POSITION[i];
        assert!(
            (j.lower + p).abs() < 1e-9 && (j.upper - p).abs() < 1e-9,
            "joint {i}"
        );
        assert!(
            (j.velocity - teleimp_fri::limits::VELOCITY[i]).abs() < 1e-9,
            "joint {i}"
        );
    }
}

#[test]
fn shipped_urdf_has_the_lwr_numbers() {
    let m = LwrModel::from_urdf_str(LWR_URDF, None).unwrap();
    assert_eq!(m.frames[m.tip].name, "lwr_flange_link");
    let mut d = LwrData::default();
    forward_kinematics(&m, &mut d, &SVector::zeros());
    let p = frame_pose(&m, &d, m.tip).translation.vector;
    assert!((p - Vector3::new(0.0, 0.0, 1.1785)).norm() < 1e-12);
    let deg = std::f64::consts::PI / 180.0;
    assert!((m.joints[1].upper - 120.0 * deg).abs() < 1e-9);
    assert!((m.joints[4].velocity - 204.0 * deg).abs() < 1e-9);
    assert_eq!(m.joints[5].effort, 38.0);
    let total: f64 = m.bodies().iter().map(|b| b.mass).sum();
    assert!((total - 13.1).abs() < 1e-12);
    // The default payload is added to the last body.
    let with = lwr4plus();
    assert!((with.bodies()[6].mass - 1.25).abs() < 1e-12);
    assert!((with.bodies()[6].com - Vector3::new(0.0, 0.0, 0.048)).norm() < 1e-12);
}

#[test]
fn fixed_joints_are_merged_into_the_body_before_them() {
    let tip = r#"<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
  <link name="l2"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>"#;
    let extra = r#"<joint name="f" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0.2 0 0" rpy="0 0 1.5707963267948966"/></joint>
  <link name="tool"><inertial><origin xyz="0 0.1 0"/><mass value="1"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>"#;
    let m = Model::<2>::from_urdf_str(&two_link(extra, tip), None).unwrap();
    assert_eq!(m.frames[m.tip].name, "tool");
    // Tool mass at (0.2, 0, 0) + Rz(90 deg) (0, 0.1, 0) = (0.1, 0, 0) in l2: combined CoM 0.1.
    let b = m.bodies()[1];
    assert!((b.mass - 2.0).abs() < 1e-12);
    assert!((b.com - Vector3::new(0.1, 0.0, 0.0)).norm() < 1e-12);
    let mut d = Data::<2>::default();
    forward_kinematics(&m, &mut d, &SVector::zeros());
    let tool = frame_pose(&m, &d, m.tip).translation.vector;
    assert!((tool - Vector3::new(0.7, 0.0, 0.5)).norm() < 1e-12);
}

#[test]
fn refusals_say_why() {
    let e = LwrModel::from_urdf_str(LWR_URDF, Some("lwr_4_link")).unwrap_err();
    assert!(
        e.to_string()
            .contains("has 4 moving joints, this model needs 7"),
        "{e}"
    );
    let prismatic = r#"<joint name="p" type="prismatic"><parent link="l1"/><child link="l2"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint><link name="l2"/>"#;
    let e = Model::<2>::from_urdf_str(&two_link("", prismatic), None).unwrap_err();
    assert!(e.to_string().contains("'p' is Prismatic"), "{e}");
    let e = Model::<1>::from_urdf_str("<robot name='x'><link", None).unwrap_err();
    assert!(matches!(e, UrdfError::Parse(_)), "{e}");
    let branch = r#"<joint name="a" type="fixed"><parent link="l1"/><child link="x"/></joint><link name="x"/>
    <joint name="b" type="fixed"><parent link="l1"/><child link="y"/></joint><link name="y"/>"#;
    let e = Model::<1>::from_urdf_str(&two_link(branch, ""), None).unwrap_err();
    assert!(e.to_string().contains("name the tip link"), "{e}");
    assert!(Model::<1>::from_urdf_str(&two_link(branch, ""), Some("y")).is_ok());
    let e = Model::<1>::from_urdf_file(std::path::Path::new("/no/such.urdf"), None).unwrap_err();
    assert!(e.to_string().contains("/no/such.urdf"), "{e}");
}

#[test]
fn a_urdf_over_the_cap_is_refused_unread() {
    let dir = std::env::temp_dir().join(format!("teleimp-urdf-cap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.urdf");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(1 << 30)
        .unwrap();
    let e = Model::<7>::from_urdf_file(&big, None).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "cannot read the URDF: {}: the file holds 1073741824 bytes (1.0 GiB): a URDF may \
             hold at most 1048576 bytes (1.0 MiB); refused unread",
            big.display()
        )
    );
    assert_eq!(teleimp_robot_model::URDF_CAP.bytes, 1 << 20);
    std::fs::remove_dir_all(&dir).unwrap();
}

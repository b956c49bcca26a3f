//! `teleimp model`: the rigid-body model of the arm at one configuration, as the
//! controllers see it: pose and Jacobian of a frame, gravity torques, their derivative and
//! the mass matrix, from the same library calls (teleimp-robot-model) the stack uses.

use std::error::Error;
use std::path::PathBuf;

use nalgebra::{SMatrix, SVector, Vector3};
use serde::Serialize;
use teleimp_robot_model::{
    crba, forward_kinematics, frame_jacobian, frame_pose, gravity_derivative, gravity_torque,
    FrameId, LwrData, LwrModel, Payload, LWR_DOF, LWR_URDF,
};

/// What `--urdf` stands for when it is not given.
pub const EMBEDDED_URDF: &str = "embedded configs/robot/kuka_lwr4plus.urdf";

const CONVENTIONS: &str = "\
Conventions:
  Frames     Everything is expressed in the base frame: the URDF's root link ('world' for
             the shipped LWR), gravity (0, 0, -9.81) m/s^2 in it. The flange frame is the
             chain's last link ('lwr_flange_link').
  pose       4x4 homogeneous transform of the --tip frame in the base frame: the rotation's
             columns are the frame's x, y, z axes; the translation is its origin, in m.
  jacobian   6x7 geometric Jacobian of the --tip frame: rows vx vy vz (m/s per rad/s, the
             velocity of the frame's origin) then wx wy wz (rad/s per rad/s), all in
             base-frame coordinates; column j belongs to joint j.
  tau_g      Generalized gravity, Nm: the joint torques that hold the robot still against
             gravity (M qdd + c + tau_g = tau), payload included.
  H          d tau_g / dq, Nm/rad: H[i][j] = d tau_g_i / d q_j (symmetric).
  M          Joint-space mass matrix, kg m^2 (symmetric, positive definite).
  --json     One JSON object on one line, keys urdf, tip, q, payload {mass, com}, pose,
             jacobian, tau_g, H, M; matrices as arrays of rows; numbers at full f64
             precision (they round-trip exactly).

Example:
  teleimp model --q=0,0.5,0,-1.2,0,0.8,0 --payload 2.5,0.01,-0.02,0.08 --json";

// The flags of `teleimp model` (the subcommand's description is on `Cmd::Model`).
#[derive(clap::Args, Debug)]
#[command(after_long_help = CONVENTIONS)]
pub struct ModelArgs {
    /// URDF of the robot: a serial chain of 7 revolute joints (fixed joints are merged),
    /// from the root link to its only leaf, which is the flange.
    /// [default: the shipped LWR 4+ URDF, configs/robot/kuka_lwr4plus.urdf, embedded in
    /// the binary]
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// Joint angles q1..q7 in rad, comma-separated, e.g. --q=0,0.5,0,-1.2,0,0.8,0.
    /// Exactly 7 finite numbers, each within its joint's limits (inclusive): a value
    /// outside them is an error, it is never clamped.
    #[arg(long, value_name = "Q1,...,Q7", allow_hyphen_values = true)]
    pub q: String,
    /// Point mass rigidly attached to the flange: MASS in kg (>= 0), X,Y,Z its position
    /// in the flange frame in m. "0,0,0,0" means no payload.
    /// [default: 1,0,0,0.06 (teleimp's LWR default: 1.0 kg at 0.06 m along the flange z
    /// axis) for the shipped URDF, no payload with --urdf]
    #[arg(long, value_name = "MASS,X,Y,Z", allow_hyphen_values = true)]
    pub payload: Option<String>,
    /// The frame whose pose and Jacobian are printed: any link of the chain (e.g.
    /// lwr_4_link), the Jacobian taken at that link's origin.
    /// [default: the chain's tip, lwr_flange_link for the LWR]. With a --urdf whose tree
    /// has several leaves, LINK also ends the chain (and carries the payload).
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
    /// Print one JSON object (see Conventions below) instead of tables.
    #[arg(long)]
    pub json: bool,
}

type Q = SVector<f64, LWR_DOF>;

/// Everything `teleimp model` prints, in the JSON layout.
#[derive(Serialize, Debug)]
struct Report {
    urdf: String,
    tip: String,
    q: [f64; LWR_DOF],
    payload: PayloadJson,
    pose: [[f64; 4]; 4],
    jacobian: [[f64; LWR_DOF]; 6],
    tau_g: [f64; LWR_DOF],
    #[serde(rename = "H")]
    h: [[f64; LWR_DOF]; LWR_DOF],
    #[serde(rename = "M")]
    m: [[f64; LWR_DOF]; LWR_DOF],
}

#[derive(Serialize, Debug)]
struct PayloadJson {
    mass: f64,
    com: [f64; 3],
}

/// Comma-separated finite numbers, one per name in `names`.
fn parse_list(flag: &str, text: &str, names: &[String]) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != names.len() {
        return Err(format!(
            "{flag} needs exactly {} comma-separated numbers, got {} in '{text}'",
            names.len(),
            parts.len()
        ));
    }
    parts
        .iter()
        .zip(names)
        .map(|(p, name)| {
            let v: f64 = p
                .parse()
                .map_err(|_| format!("{flag}: {name}: '{p}' is not a number"))?;
            if !v.is_finite() {
                return Err(format!("{flag}: {name}: {p} is not a finite number"));
            }
            Ok(v)
        })
        .collect()
}

/// The joint angles of `--q`, checked against the model's joint limits.
fn parse_q(text: &str, model: &LwrModel) -> Result<Q, String> {
    let names: Vec<String> = (model.joints.iter().enumerate())
        .map(|(i, j)| format!("joint {} ({})", i + 1, j.name))
        .collect();
    let v = parse_list("--q", text, &names)?;
    let q = Q::from_column_slice(&v);
    for ((joint, name), &x) in model.joints.iter().zip(&names).zip(q.iter()) {
        if !(joint.lower <= x && x <= joint.upper) {
            return Err(format!(
                "--q: {name} = {x} rad ({:.2} deg) is outside its limits \
                 [{}, {}] rad ([{:.2}, {:.2}] deg)",
                x.to_degrees(),
                joint.lower,
                joint.upper,
                joint.lower.to_degrees(),
                joint.upper.to_degrees(),
            ));
        }
    }
    Ok(q)
}

fn parse_payload(text: &str) -> Result<Payload, String> {
    let names = ["mass", "x", "y", "z"].map(String::from);
    let v = parse_list("--payload", text, &names)?;
    if v[0] < 0.0 {
        return Err(format!("--payload: mass {} kg is negative", v[0]));
    }
    Ok(Payload {
        mass: v[0],
        com: Vector3::new(v[1], v[2], v[3]),
    })
}

/// The model and the name `urdf` reports for it.
fn load(args: &ModelArgs) -> Result<(LwrModel, String), Box<dyn Error>> {
    let Some(path) = &args.urdf else {
        let model = LwrModel::from_urdf_str(LWR_URDF, None)?;
        return Ok((model, EMBEDDED_URDF.to_string()));
    };
    let model = match LwrModel::from_urdf_file(path, None) {
        Ok(m) => m,
        // A tree with several leaves: the chain ends at the named tip.
        Err(_) if args.tip.is_some() => LwrModel::from_urdf_file(path, args.tip.as_deref())?,
        Err(e) if e.to_string().contains("leaves") => {
            return Err(format!("{e} (with --tip LINK)").into())
        }
        Err(e) => return Err(e.into()),
    };
    Ok((model, path.display().to_string()))
}

fn frame_id(model: &LwrModel, name: &Option<String>) -> Result<FrameId, String> {
    let Some(name) = name else {
        return Ok(model.tip);
    };
    model.frame(name).ok_or_else(|| {
        let names: Vec<&str> = model.frames.iter().map(|f| f.name.as_str()).collect();
        format!(
            "--tip: no frame '{name}' in the chain; its frames are: {}",
            names.join(", ")
        )
    })
}

fn rows<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> [[f64; C]; R] {
    core::array::from_fn(|r| core::array::from_fn(|c| m[(r, c)]))
}

pub fn model(args: ModelArgs) -> Result<(), Box<dyn Error>> {
    let (mut model, urdf) = load(&args)?;
    let q = parse_q(&args.q, &model)?;
    let (payload, source) = match &args.payload {
        Some(p) => (parse_payload(p)?, "--payload"),
        None if args.urdf.is_none() => (Payload::default_lwr(), "default for the shipped URDF"),
        None => (Payload::NONE, "default for a --urdf"),
    };
    model.set_payload(payload);
    let frame = frame_id(&model, &args.tip)?;

    let mut data = LwrData::default();
    forward_kinematics(&model, &mut data, &q);
    let report = Report {
        urdf,
        tip: model.frames[frame].name.clone(),
        q: q.into(),
        payload: PayloadJson {
            mass: payload.mass,
            com: payload.com.into(),
        },
        pose: rows(&frame_pose(&model, &data, frame).to_homogeneous()),
        jacobian: rows(&frame_jacobian(&model, &data, frame)),
        tau_g: gravity_torque(&model, &data).into(),
        h: rows(&gravity_derivative(&model, &data)),
        m: rows(&crba(&model, &data)),
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", human(&model, &report, source));
    }
    Ok(())
}

/// `x` with `prec` decimals, without the sign of a value that rounds to zero.
fn num(x: f64, prec: usize) -> String {
    let s = format!("{x:.prec$}");
    match s.strip_prefix('-') {
        Some(abs) if abs.bytes().all(|b| b == b'0' || b == b'.') => abs.to_string(),
        _ => s,
    }
}

/// A matrix with row and column labels, right-aligned columns of `width`.
fn table<const C: usize>(
    out: &mut String,
    title: &str,
    row_labels: &[&str],
    col_labels: &[String; C],
    m: &[[f64; C]],
    prec: usize,
    width: usize,
) {
    use std::fmt::Write;
    let lw = row_labels.iter().map(|l| l.len()).max().unwrap_or(0);
    let _ = writeln!(out, "\n{title}");
    let _ = write!(out, "  {:lw$}", "");
    for c in col_labels {
        let _ = write!(out, " {c:>width$}");
    }
    out.push('\n');
    for (label, row) in row_labels.iter().zip(m) {
        let _ = write!(out, "  {label:<lw$}");
        for &x in row {
            let _ = write!(out, " {:>width$}", num(x, prec));
        }
        out.push('\n');
    }
}

fn human(model: &LwrModel, r: &Report, payload_source: &str) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let base = &model.frames[0].name;
    let flange = &model.frames[model.tip].name;
    let g = model.gravity;
    let _ = writeln!(out, "model    {} ({})", model.name, r.urdf);
    let _ = writeln!(
        out,
        "frames   base '{base}' (gravity [{}, {}, {}] m/s^2), flange '{flange}', tip '{}'",
        g.x, g.y, g.z, r.tip
    );
    let p = &r.payload;
    if p.mass > 0.0 {
        let _ = writeln!(
            out,
            "payload  {} kg at [{}, {}, {}] m in the flange frame ({payload_source})",
            p.mass, p.com[0], p.com[1], p.com[2]
        );
    } else {
        let _ = writeln!(out, "payload  none ({payload_source})");
    }

    // Per joint: configuration, limits and gravity torque.
    let names: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
    let nw = names.iter().map(|n| n.len()).max().unwrap_or(0).max(5);
    let _ = writeln!(
        out,
        "\n  {:<3} {:<nw$} {:>10} {:>9} {:>9} {:>9} {:>11}",
        "#", "joint", "q [rad]", "q [deg]", "min [deg]", "max [deg]", "tau_g [Nm]"
    );
    for (i, j) in model.joints.iter().enumerate() {
        let _ = writeln!(
            out,
            "  {:<3} {:<nw$} {:>10} {:>9} {:>9} {:>9} {:>11}",
            i + 1,
            j.name,
            num(r.q[i], 6),
            num(r.q[i].to_degrees(), 3),
            num(j.lower.to_degrees(), 2),
            num(j.upper.to_degrees(), 2),
            num(r.tau_g[i], 5),
        );
    }

    let xyzp: [String; 4] = ["x".into(), "y".into(), "z".into(), "p [m]".into()];
    table(
        &mut out,
        &format!(
            "pose of '{}' in the base frame '{base}' (axes x y z, origin p)",
            r.tip
        ),
        &["", "", "", ""],
        &xyzp,
        &r.pose,
        6,
        10,
    );
    let joints: [String; LWR_DOF] = core::array::from_fn(|i| format!("q{}", i + 1));
    table(
        &mut out,
        &format!(
            "jacobian of '{}' at its origin, base frame (v [m/s], w [rad/s] per rad/s)",
            r.tip
        ),
        &["vx", "vy", "vz", "wx", "wy", "wz"],
        &joints,
        &r.jacobian,
        6,
        10,
    );
    let tau_labels: Vec<String> = (1..=LWR_DOF).map(|i| format!("tau_g{i}")).collect();
    let tau_labels: Vec<&str> = tau_labels.iter().map(String::as_str).collect();
    table(
        &mut out,
        "H = d tau_g / dq [Nm/rad] (row i: d tau_g_i / d q_j)",
        &tau_labels,
        &joints,
        &r.h,
        5,
        10,
    );
    let q_labels: Vec<&str> = joints.iter().map(String::as_str).collect();
    table(
        &mut out,
        "M, joint-space mass matrix [kg m^2]",
        &q_labels,
        &joints,
        &r.m,
        6,
        10,
    );
    out
}

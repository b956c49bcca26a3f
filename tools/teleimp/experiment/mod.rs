//! `teleimp experiment`: the paper's section IV as commands, in lock-step on the simulated
//! robot (crates/experiment): figures (SVG), report.md and report.json in `--out`. Two runs
//! with the same options write the same bytes.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand, ValueEnum};
use serde_json::{json, Value};
use teleimp_experiment::paper1::{self, Paper1};
use teleimp_experiment::paper2::{self, Paper2};
use teleimp_experiment::scene::{Choices, Norm, Weight};

use teleimp_runtime::progress::Progress;

mod figures;
mod report;
mod sensitivity;

#[derive(Subcommand, Debug)]
pub enum Experiment {
    /// Both experiments of the paper's section IV: fig2-fig5 (SVG), report.md and
    /// report.json in --out, next to the paper's figures.
    Paper(PaperArgs),
    /// Experiment 1 alone: posture A, min-effort from t = 1 s to B, the operator presses
    /// the peg into the hole, the soft switch hands over to CMS-CDS (posture C), against
    /// the same run without redundancy control (fig2, fig3).
    #[command(name = "paper-1")]
    Paper1(PaperArgs),
    /// Experiment 2 alone: a simulated operator's teleoperated peg-in-hole (EMG through the
    /// estimator to K_h, the wrist through motion capture) recorded once and replayed
    /// through the Cartesian baseline, CMS-CDS and CMS alone: forces, C_g, the SEI of
    /// eq. 18 (fig4, fig5).
    #[command(name = "paper-2")]
    Paper2(PaperArgs),
    /// How the two reductions depend on what the paper does not give: C_g reduction over
    /// random start postures for W = I and 1/tau_max^2 and payloads 0, 0.5, 1 kg; C_g
    /// against the swivel angle at the task pose; the CMS-CDS reduction over random K_h in
    /// both norms against CMS alone at A and at B (sensitivity.md, sensitivity.json,
    /// fig_sensitivity.svg).
    Sensitivity(SensitivityArgs),
    /// Beyond the paper: experiment 1 with the peg's axis free (the peg is symmetric about
    /// it), a task of 5 DoF with 2 of redundancy for both solvers, against the paper's
    /// 1-DoF task in the same scenario (fig_relaxed.svg, report.md, report.json).
    Relaxed(PaperArgs),
}

#[derive(Args, Debug, Clone)]
pub struct SensitivityArgs {
    /// Directory for the figure and reports (created if missing; files in it are
    /// replaced).
    #[arg(long)]
    out: PathBuf,
    /// Random start postures per W and payload.
    #[arg(long, default_value_t = 50)]
    starts: usize,
    /// Random K_h per norm.
    #[arg(long, default_value_t = 50)]
    k_h: usize,
    /// Seed of the start postures and the K_h.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated operators for experiment 2's SEI, seeds 1, 2, ... (each a recorded run
    /// replayed through CMS-CDS and CMS alone).
    #[arg(long, default_value_t = 30)]
    operators: usize,
    #[command(flatten)]
    choices: ChoiceArgs,
}

#[derive(Args, Debug, Clone)]
pub struct PaperArgs {
    /// Directory for the figures and reports (created if missing; files in it are
    /// replaced).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    choices: ChoiceArgs,
}

/// The CHOICES the paper does not give (each is written to report.json).
#[derive(Args, Debug, Clone)]
pub struct ChoiceArgs {
    /// W of eq. 3: `identity` (C_g in Nm^2) or `inverse-torque-squared` (1/tau_max^2).
    #[arg(long, value_enum, default_value_t = WeightArg::Identity)]
    w: WeightArg,
    /// Payload on the flange (at 0.06 m along its z axis), kg.
    #[arg(long, default_value_t = 0.0)]
    payload_kg: f64,
    /// Posture A: rad of self-motion (flange held) from robot-sim's start posture.
    #[arg(long, default_value_t = 2.8, allow_negative_numbers = true)]
    swivel: f64,
    /// Gradient gain alpha of the minimum-effort controller [default: 0.003 with W = I,
    /// 100 with 1/tau_max^2, whose C_g is about 1e4 times smaller].
    #[arg(long)]
    alpha: Option<f64>,
    /// Length of experiment 1, simulated s.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// The soft switch: below F_0 the command is exactly q_e, N.
    #[arg(long, default_value_t = 2.0)]
    f_0: f64,
    /// The soft switch: above F_0 + F_c the command is exactly q_c, N.
    #[arg(long, default_value_t = 5.0)]
    f_c: f64,
    /// The stiffness error norm CMS-CDS descends in experiment 2 and the relaxed task:
    /// `printed` (eq. 15's plain norm of vect(K_h - K_real)) or `weighted` (vect() blocks
    /// weighted 1/1000 m/N, 1/100, 1/20 rad/Nm, the shipped solver's). Experiment 1 runs
    /// and reports both.
    #[arg(long, value_enum, default_value_t = NormArg::Printed)]
    norm: NormArg,
    /// Seed of the simulated operator of experiment 2 (its EMG, arm and noise). 25: one
    /// whose stiffness rises with co-contraction on all three axes, as the paper's does
    /// (the simulated operators' M_sigma has random signs).
    #[arg(long, default_value_t = 25)]
    operator_seed: u64,
}

#[derive(ValueEnum, Debug, Clone, Copy)]
enum NormArg {
    Printed,
    Weighted,
}

#[derive(ValueEnum, Debug, Clone, Copy)]
enum WeightArg {
    Identity,
    InverseTorqueSquared,
}

impl ChoiceArgs {
    fn choices(&self) -> Result<Choices, String> {
        let w = match self.w {
            WeightArg::Identity => Weight::Identity,
            WeightArg::InverseTorqueSquared => Weight::InverseTorqueSquared,
        };
        let c = Choices {
            w,
            payload_kg: self.payload_kg,
            swivel_rad: self.swivel,
            alpha: self.alpha.unwrap_or(w.default_alpha()),
            seconds: self.seconds,
            f_0: self.f_0,
            f_c: self.f_c,
            operator_seed: self.operator_seed,
            norm: match self.norm {
                NormArg::Printed => Norm::Printed,
                NormArg::Weighted => Norm::Weighted,
            },
            ..Choices::default()
        };
        c.check().map_err(|e| match e {
            // The key is a field of Choices: name the option instead.
            teleimp_experiment::Error::Choice { key, why } => {
                let flag = match key.as_str() {
                    "swivel_rad" => "swivel".to_string(),
                    k => k.replace('_', "-"),
                };
                format!("--{flag}: {why}")
            }
            other => other.to_string(),
        })?;
        Ok(c)
    }
}

/// Experiment 1 in both norms: the printed one (the figures, the paper's number) and the
/// shipped solver's weighted one.
pub struct Experiment1 {
    pub printed: Paper1,
    pub weighted: Paper1,
}

fn experiment_1(
    c: &Choices,
    progress: &mut Progress,
    at: f64,
) -> Result<Experiment1, teleimp_experiment::Error> {
    let printed = Choices {
        norm: Norm::Printed,
        ..c.clone()
    };
    let weighted = Choices {
        norm: Norm::Weighted,
        ..c.clone()
    };
    let p = paper1::run(&printed, |f| progress.set(at + f, "experiment 1"))?;
    let w = paper1::run(&weighted, |f| {
        progress.set(at + 1.0 + f, "experiment 1, weighted norm")
    })?;
    Ok(Experiment1 {
        printed: p,
        weighted: w,
    })
}

fn prepare(out: &Path) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| format!("--out {}: {e}", out.display()))
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

pub fn run(e: Experiment) -> Result<(), Box<dyn std::error::Error>> {
    let (args, which, one, two) = match &e {
        Experiment::Paper(a) => (a, "paper", true, true),
        Experiment::Paper1(a) => (a, "paper-1", true, false),
        Experiment::Paper2(a) => (a, "paper-2", false, true),
        Experiment::Sensitivity(a) => return sensitivity::run(a),
        Experiment::Relaxed(a) => return relaxed(a),
    };
    let c = args.choices.choices()?;
    prepare(&args.out)?;
    let total = if one { 2.0 } else { 0.0 } + if two { 1.0 } else { 0.0 };
    let mut progress = Progress::new(total, true);
    let mut report = report::Report::new(&c);
    let mut files = vec![];
    if one {
        let e1 = experiment_1(&c, &mut progress, 0.0)?;
        figures_1(&args.out, &e1)?;
        report.experiment_1(&e1);
        files.extend(["fig2.svg", "fig3.svg"]);
    }
    if two {
        let at = if one { 2.0 } else { 0.0 };
        let q0 = paper1::posture_a(&c, &c.model())?;
        let e2 = paper2::run(&c, &q0, |f| progress.set(at + f, "experiment 2"))?;
        figures_2(&args.out, &e2)?;
        report.experiment_2(&e2);
        files.extend(["fig4.svg", "fig5.svg"]);
    }
    progress.finish();
    write(&args.out.join("report.json"), &report.json())?;
    write(&args.out.join("report.md"), &report.markdown())?;
    let pngs = figures::with_png(&args.out, &files)?;
    print!("{}", report.markdown());
    println!(
        "teleimp experiment {which}: {}, report.md, report.json in {}",
        files
            .iter()
            .map(|f| f.to_string())
            .chain(pngs)
            .collect::<Vec<_>>()
            .join(", "),
        args.out.display()
    );
    Ok(())
}

/// `experiment relaxed`: experiment 1 with the 1-DoF and the 5-DoF task.
fn relaxed(args: &PaperArgs) -> Result<(), Box<dyn std::error::Error>> {
    use figures::*;
    let c = args.choices.choices()?;
    prepare(&args.out)?;
    let mut progress = Progress::new(2.0, true);
    let full = paper1::run(&c, |f| progress.set(f, "1-DoF task"))?;
    let free = Choices {
        relaxed: true,
        ..c.clone()
    };
    let relaxed = paper1::run(&free, |f| progress.set(1.0 + f, "peg axis free"))?;
    progress.finish();
    let mut report = report::Report::new(&c);
    report.relaxed(&full, &relaxed);
    write(&args.out.join("report.json"), &report.json())?;
    write(&args.out.join("report.md"), &report.markdown())?;

    let (a, b) = (&full.summary, &relaxed.summary);
    let e0 = full
        .series
        .first()
        .map_or(1.0, |x| x.stiffness_error)
        .max(1e-12);
    let pts = |r: &Paper1, f: &dyn Fn(&paper1::Sample) -> f64| -> Vec<(f64, f64)> {
        r.series.iter().map(|x| (x.t, f(x))).collect()
    };
    let costs = Panel::new(
        "Normalised costs: the paper's task (1 DoF of redundancy) and the peg's axis free (2)",
        "t (s)",
        "cost / cost at A",
        vec![
            Line::solid("C_g, 1 DoF", BLUE_, pts(&full, &|x| x.c_g / a.c_g_a)),
            Line::solid(
                "C_g, axis free",
                GREEN_,
                pts(&relaxed, &|x| x.c_g / b.c_g_a),
            ),
            Line::dashed(
                "C_g, no redundancy control",
                GREY,
                pts(&full, &|x| x.c_g_without / a.c_g_a),
            ),
            Line::solid(
                "stiffness error, 1 DoF",
                ORANGE,
                pts(&full, &|x| x.stiffness_error / e0),
            ),
            Line::solid(
                "stiffness error, axis free",
                RED_,
                pts(&relaxed, &|x| x.stiffness_error / e0),
            ),
            Line::dashed(
                "stiffness error, CMS alone",
                BLACK_,
                pts(&full, &|x| x.stiffness_error_without / e0),
            ),
        ],
    );
    let joints = Panel::new(
        "Joint angles with the peg's axis free",
        "t (s)",
        "q (rad)",
        (0..7)
            .map(|i| {
                Line::solid(
                    &format!("q{}", i + 1),
                    PALETTE[i],
                    pts(&relaxed, &|x| x.q[i]),
                )
            })
            .collect(),
    );
    figure(
        &args.out.join("fig_relaxed.svg"),
        "Beyond the paper: the peg's axis free (5-DoF task) against the whole flange pose",
        2,
        1,
        &[costs, joints],
    )?;
    let pngs = with_png(&args.out, &["fig_relaxed.svg"])?.join(", ");
    print!("{}", report.markdown());
    println!(
        "teleimp experiment relaxed: fig_relaxed.svg {pngs}, report.md, report.json in {}",
        args.out.display()
    );
    Ok(())
}

/// Figures 4 and 5 of the paper from experiment 2.
fn figures_2(out: &Path, e: &Paper2) -> Result<(), Box<dyn std::error::Error>> {
    use figures::*;
    let norm = |f: &[f64; 3]| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    let over = |r: &paper2::Replay, f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
        (0..r.t.len()).map(|i| (r.t[i], f(i))).collect()
    };
    let forces = Panel::new(
        "Interaction force: Cartesian Tele-Impedance vs CMS-CDS",
        "t (s)",
        "|F| (N)",
        vec![
            Line::solid(
                "Cartesian",
                BLACK_,
                over(&e.cartesian, &|i| norm(&e.cartesian.force[i])),
            ),
            Line::solid(
                "CMS-CDS",
                BLUE_,
                over(&e.cms_cds, &|i| norm(&e.cms_cds.force[i])),
            ),
            Line::dashed(
                "CMS only",
                RED_,
                over(&e.cms_only, &|i| norm(&e.cms_only.force[i])),
            ),
        ],
    );
    let c_g = Panel::new(
        "C_g along the motion (minimum effort in free motion, handed over in contact)",
        "t (s)",
        "C_g",
        vec![
            Line::solid(
                "with minimum effort (the whole graph)",
                BLUE_,
                over(&e.graph, &|i| e.graph.c_g[i]),
            ),
            Line::dashed(
                "without (CMS-CDS alone)",
                RED_,
                over(&e.cms_cds, &|i| e.cms_cds.c_g[i]),
            ),
        ],
    );
    let bars = Panel::bars(
        "Stiffness error index (eq. 18)",
        "SEI",
        Bars {
            groups: ["x", "y", "z", "mean"].map(String::from).to_vec(),
            series: vec![
                ("Cartesian".into(), BLACK_, e.cartesian.sei.to_vec()),
                ("CMS-CDS".into(), BLUE_, e.cms_cds.sei.to_vec()),
                ("CMS only".into(), RED_, e.cms_only.sei.to_vec()),
            ],
        },
    );
    figure(
        &out.join("fig4.svg"),
        "Fig. 4: teleoperated peg-in-hole, the recorded operator replayed through three controllers",
        3,
        1,
        &[forces, c_g, bars],
    )?;

    let r = &e.cms_cds;
    let emg = Panel::new(
        "EMG envelopes (the estimator's input)",
        "t (s)",
        "envelope (MVC units)",
        (0..8)
            .map(|ch| {
                let pts = (0..e.envelopes.len().min(r.t.len()))
                    .map(|i| (r.t[i], e.envelopes[i][ch]))
                    .collect();
                Line::solid(&format!("ch {}", ch + 1), PALETTE[ch], pts)
            })
            .collect(),
    );
    let k_cms = Panel::new(
        "k_cms of CMS-CDS against its reference (the CMS-only least-squares fit)",
        "t (s)",
        "k_cms (Nm/rad)",
        vec![
            Line::solid("CMS-CDS k_cms", BLUE_, over(r, &|i| r.k_cms[i])),
            Line::dashed(
                "reference (CMS-only fit)",
                BLACK_,
                over(&e.cms_only, &|i| e.cms_only.k_cms[i]),
            ),
        ],
    );
    let zz = Panel::new(
        "Translational stiffness along z: desired (EMG) and realised",
        "t (s)",
        "K_zz (N/m)",
        vec![
            Line::solid("desired K_h", BLACK_, over(r, &|i| r.k_des_diag[i][2])),
            Line::solid("CMS-CDS", BLUE_, over(r, &|i| r.k_real_diag[i][2])),
            Line::dashed(
                "CMS only",
                RED_,
                over(&e.cms_only, &|i| e.cms_only.k_real_diag[i][2]),
            ),
        ],
    );
    figure(
        &out.join("fig5.svg"),
        "Fig. 5: EMG, the estimated stiffness and k_cms",
        3,
        1,
        &[emg, k_cms, zz],
    )?;
    Ok(())
}

/// Figures 2 and 3 of the paper from experiment 1.
fn figures_1(out: &Path, e: &Experiment1) -> Result<(), Box<dyn std::error::Error>> {
    use figures::*;
    let r = &e.printed;
    let s = &r.summary;
    let e0 = r
        .series
        .first()
        .map_or(1.0, |x| x.stiffness_error)
        .max(1e-12);
    let pts = |f: &dyn Fn(&paper1::Sample) -> f64| -> Vec<(f64, f64)> {
        r.series.iter().map(|x| (x.t, f(x))).collect()
    };
    let costs = Panel::new(
        "Normalised costs (dashed: no redundancy control, the robot left at A)",
        "t (s)",
        "cost / cost at A",
        vec![
            Line::solid("C_g / C_g(A)", BLUE_, pts(&|x| x.c_g / s.c_g_a)),
            Line::dashed(
                "C_g, robot left at A",
                BLUE_,
                pts(&|x| x.c_g_without / s.c_g_a),
            ),
            Line::solid(
                "|vect(K_h - K_real)| / at A",
                ORANGE,
                pts(&|x| x.stiffness_error / e0),
            ),
            Line::dashed(
                "stiffness error, CMS alone at A",
                ORANGE,
                pts(&|x| x.stiffness_error_without / e0),
            ),
        ],
    );
    let force = Panel::new(
        "Interaction force and the soft switch",
        "t (s)",
        "|F| (N), 10 xi",
        vec![
            Line::solid("|F| (N)", RED_, pts(&|x| x.force)),
            Line::solid("10 xi", GREEN_, pts(&|x| 10.0 * x.xi)),
        ],
    );
    let joints = Panel::new(
        "Joint angles",
        "t (s)",
        "q (rad)",
        (0..7)
            .map(|i| Line::solid(&format!("q{}", i + 1), PALETTE[i], pts(&|x| x.q[i])))
            .collect(),
    );
    figure(
        &out.join("fig2.svg"),
        "Fig. 2: min-effort from t = 1 s (A to B), press, soft switch, CMS-CDS (B to C)",
        3,
        1,
        &[costs, force, joints],
    )?;

    let planes = [(0, 1, "xy"), (0, 2, "xz"), (1, 2, "yz")];
    let axis = ["x", "y", "z"];
    let panels: Vec<Panel> = planes
        .iter()
        .map(|&(a, b, name)| {
            let mut p = Panel::new(
                &format!("{name} plane"),
                &format!("F_{} per unit displacement (N/m)", axis[a]),
                &format!("F_{} per unit displacement (N/m)", axis[b]),
                vec![
                    Line::solid(
                        "Cartesian (desired K_h)",
                        BLACK_,
                        paper1::ellipse(&s.k_desired_xyz, a, b, 120),
                    ),
                    Line::solid(
                        "CMS-CDS (at C)",
                        BLUE_,
                        paper1::ellipse(&s.k_cms_cds_xyz, a, b, 120),
                    ),
                    Line::dashed(
                        "CMS only (robot at A)",
                        RED_,
                        paper1::ellipse(&s.k_cms_only_xyz, a, b, 120),
                    ),
                ],
            );
            p.equal = true;
            p
        })
        .collect();
    figure(
        &out.join("fig3.svg"),
        "Fig. 3: translational stiffness ellipses (K applied to unit displacements in the plane)",
        1,
        3,
        &panels,
    )?;
    Ok(())
}

/// The choices as report.json lists them.
pub fn choices_json(c: &Choices) -> Value {
    serde_json::to_value(c).unwrap_or_else(|e| json!({ "error": e.to_string() }))
}

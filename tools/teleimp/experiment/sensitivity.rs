//! `teleimp experiment sensitivity`: the distributions behind the paper's two numbers.

use std::path::Path;

use serde_json::json;
use teleimp_experiment::paper1;
use teleimp_experiment::scene::{Norm, Weight};
use teleimp_experiment::sensitivity as sens;

use super::figures::*;
use super::{prepare, write, SensitivityArgs};
use teleimp_runtime::progress::Progress;

const WEIGHTS: [Weight; 2] = [Weight::Identity, Weight::InverseTorqueSquared];
const PAYLOADS: [f64; 3] = [0.0, 0.5, 1.0];

fn w_name(w: Weight) -> &'static str {
    match w {
        Weight::Identity => "W = I",
        Weight::InverseTorqueSquared => "W = 1/tau_max^2",
    }
}

pub fn run(a: &SensitivityArgs) -> Result<(), Box<dyn std::error::Error>> {
    let count = |min: f64| teleimp_config::Range::closed(min, 1000.0, "");
    count(10.0).flag("starts", a.starts as f64)?;
    count(10.0).flag("k-h", a.k_h as f64)?;
    count(5.0).flag("operators", a.operators as f64)?;
    let c = a.choices.choices()?;
    prepare(&a.out)?;
    let combos = WEIGHTS.len() * PAYLOADS.len();
    let mut progress = Progress::new((combos + 3) as f64, true);
    let starts = sens::start_postures(&c.model(), a.starts, a.seed);
    let mut over_starts = vec![];
    for (i, (w, m)) in WEIGHTS
        .iter()
        .flat_map(|w| PAYLOADS.iter().map(move |m| (*w, *m)))
        .enumerate()
    {
        let label = format!("C_g, {}, {m} kg", w_name(w));
        over_starts.push(sens::c_g_over_starts(&c, w, m, &starts, &mut |f| {
            progress.set(i as f64 + f, &label)
        }));
    }
    let profiles: Vec<_> = WEIGHTS
        .iter()
        .flat_map(|w| [0.0, 1.0].map(|m| sens::c_g_against_swivel(&c, *w, m, 0.05, 5.75)))
        .collect();
    let model = c.model();
    let q_a = paper1::posture_a(&c, &model)?;
    let mut p = teleimp_control::min_effort::MinEffortParams::for_model(&model);
    p.w = c.w(&model);
    p.alpha = c.w.default_alpha();
    let (q_b, _) = sens::descend_c_g(&model, &p, &q_a, 30.0);
    let mut sweeps = vec![];
    for (i, norm) in [Norm::Printed, Norm::Weighted].into_iter().enumerate() {
        let label = format!("CMS-CDS over K_h, {norm:?} norm");
        sweeps.push(sens::cms_cds_over_k_h(
            &c,
            &q_a,
            &q_b,
            norm,
            a.k_h,
            a.seed,
            &mut |f| progress.set((combos + i) as f64 + f, &label),
        )?);
    }
    let sei = sens::sei_over_operators(&c, &q_a, a.operators, 1, &mut |f| {
        progress.set((combos + 2) as f64 + f, "experiment 2's SEI over operators")
    })?;
    progress.finish();

    let mut md = String::from(
        "# teleimp: sensitivity of the paper's two numbers\n\n\
         ## C_g reduction by minimum effort from random start postures (paper: about 22 %)\n\n\
         | W | payload | starts | median | p90 | share >= 22 % |\n|---|---|---|---|---|---|\n",
    );
    for s in &over_starts {
        md.push_str(&format!(
            "| {} | {} kg | {} | {:.1} % | {:.1} % | {:.0} % |\n",
            w_name(s.w),
            s.payload_kg,
            s.reductions_percent.len(),
            s.median_percent,
            s.p90_percent,
            100.0 * s.share_at_least_22_percent
        ));
    }
    md.push_str(
        "\n## C_g along the whole self-motion at the task pose (robot-sim's start posture, swivel 0)\n\n\
         | W | payload | min / max inside the limits | reduction from the worst posture |\n|---|---|---|---|\n",
    );
    for p in &profiles {
        let inside: Vec<f64> = p
            .c_g
            .iter()
            .zip(&p.inside_limits)
            .filter(|(_, ok)| **ok)
            .map(|(c, _)| *c)
            .collect();
        let (lo, hi) = inside.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(*v), hi.max(*v))
        });
        md.push_str(&format!(
            "| {} | {} kg | {:.4} / {:.4} | {:.1} % |\n",
            w_name(p.w),
            p.payload_kg,
            lo,
            hi,
            100.0 * (1.0 - lo / hi)
        ));
    }
    md.push_str(&format!(
        "\n## CMS-CDS against CMS alone over {} random K_h (paper: 11.2 %)\n\n\
         Translational eigenvalues 200..1500 N/m along random axes, rotational 20 I Nm/rad; \
         A as in experiment 1, B min-effort's descent from it (kinematic, the flange held), \
         CMS-CDS from A for 20 s.\n\n\
         | norm | median against CMS at A | median against CMS at B | share >= 11.2 % (at A) |\n|---|---|---|---|\n",
        a.k_h
    ));
    for s in &sweeps {
        md.push_str(&format!(
            "| {:?} | {:.1} % | {:.1} % | {:.0} % |\n",
            s.norm,
            s.median_against_a_percent,
            s.median_against_b_percent,
            100.0 * s.share_at_least_11_2_against_a
        ));
    }
    md.push_str(&format!(
        "\n## Experiment 2's SEI over {} simulated operators (paper: CMS-CDS below CMS alone)\n\n\
         Seeds 1..={}: each operator's run recorded once and replayed through CMS-CDS alone and \
         CMS alone from A (as `paper-2`), the SEI of eq. 18 over the 10 s.\n\n\
         | axis | share of operators with CMS-CDS lower | median SEI_cms_cds / SEI_cms_only |\n\
         |---|---|---|\n",
        a.operators, a.operators
    ));
    for (i, axis) in ["x", "y", "z", "mean"].iter().enumerate() {
        md.push_str(&format!(
            "| {axis} | {:.0} % | {:.3} |\n",
            100.0 * sei.share_cms_cds_lower[i],
            sei.median_ratio[i]
        ));
    }
    md.push_str(&format!(
        "| x, y and z at once | {:.0} % | - |\n",
        100.0 * sei.share_lower_on_every_axis
    ));
    let report = json!({
        "choices": super::choices_json(&c),
        "seed": a.seed,
        "c_g_over_starts": over_starts,
        "c_g_against_swivel": profiles,
        "cms_cds_over_k_h": sweeps,
        "sei_over_operators": sei,
    });
    write(
        &a.out.join("sensitivity.json"),
        &(serde_json::to_string_pretty(&report)? + "\n"),
    )?;
    write(&a.out.join("sensitivity.md"), &md)?;
    figure_sensitivity(&a.out, &over_starts, &profiles, &sweeps, &sei)?;
    let pngs = with_png(&a.out, &["fig_sensitivity.svg"])?.join(", ");
    print!("{md}");
    println!(
        "teleimp experiment sensitivity: fig_sensitivity.svg {pngs}, sensitivity.md, sensitivity.json in {}",
        a.out.display()
    );
    Ok(())
}

/// Sorted values against their rank (an empirical distribution).
fn sorted_by_rank(v: impl Iterator<Item = f64>) -> Vec<(f64, f64)> {
    let mut v: Vec<f64> = v.collect();
    v.sort_by(f64::total_cmp);
    let n = v.len().max(1) as f64;
    v.into_iter()
        .enumerate()
        .map(|(i, x)| ((i as f64 + 0.5) / n, x))
        .collect()
}

fn figure_sensitivity(
    out: &Path,
    starts: &[sens::Starts],
    profiles: &[sens::Profile],
    sweeps: &[sens::KhSweep],
    sei: &sens::SeiSweep,
) -> Result<(), Error> {
    let starts_panel = Panel::new(
        "C_g reduction from random starts, sorted (paper: about 22 %)",
        "share of starts",
        "C_g reduction (%)",
        starts
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let label = format!("{}, {} kg", w_name(s.w), s.payload_kg);
                let pts = sorted_by_rank(s.reductions_percent.iter().copied());
                if s.w == Weight::Identity {
                    Line::solid(&label, PALETTE[i], pts)
                } else {
                    Line::dashed(&label, PALETTE[i], pts)
                }
            })
            .collect(),
    );
    let swivel_panel = Panel::new(
        "C_g along the self-motion at the task pose, normalised by its value at swivel 0",
        "swivel: arc of self-motion from robot-sim's start posture (rad)",
        "C_g / C_g(swivel 0)",
        profiles
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let c0 = p.c_g[p.swivel_rad.iter().position(|s| *s == 0.0).unwrap_or(0)];
                let pts = p
                    .swivel_rad
                    .iter()
                    .zip(&p.c_g)
                    .map(|(s, c)| (*s, c / c0))
                    .collect();
                Line::solid(
                    &format!("{}, {} kg", w_name(p.w), p.payload_kg),
                    PALETTE[i],
                    pts,
                )
            })
            .collect(),
    );
    let k_panel = Panel::new(
        "CMS-CDS against CMS alone over random K_h, sorted (paper: 11.2 %)",
        "share of K_h",
        "stiffness error reduction (%)",
        sweeps
            .iter()
            .flat_map(|s| {
                let n = format!("{:?}", s.norm).to_lowercase();
                [
                    Line::solid(
                        &format!("{n} norm, against CMS at A"),
                        if s.norm == Norm::Printed {
                            BLUE_
                        } else {
                            ORANGE
                        },
                        sorted_by_rank(s.cases.iter().map(|k| k.against_a_percent)),
                    ),
                    Line::dashed(
                        &format!("{n} norm, against CMS at B"),
                        if s.norm == Norm::Printed {
                            BLUE_
                        } else {
                            ORANGE
                        },
                        sorted_by_rank(s.cases.iter().map(|k| k.against_b_percent)),
                    ),
                ]
            })
            .collect(),
    );
    let sei_panel = Panel::new(
        "Experiment 2: SEI of CMS-CDS over CMS alone's per simulated operator, sorted (below 1: CMS-CDS better)",
        "share of operators",
        "SEI_cms_cds / SEI_cms_only",
        ["x", "y", "z", "mean"]
            .iter()
            .enumerate()
            .map(|(a, axis)| {
                let pts = sorted_by_rank(sei.cases.iter().map(|k| k.cms_cds[a] / k.cms_only[a]));
                if a == 3 {
                    Line::dashed(axis, PALETTE[a], pts)
                } else {
                    Line::solid(axis, PALETTE[a], pts)
                }
            })
            .collect(),
    );
    figure(
        &out.join("fig_sensitivity.svg"),
        "Sensitivity: the paper's results against its unstated choices",
        4,
        1,
        &[starts_panel, swivel_panel, k_panel, sei_panel],
    )
}

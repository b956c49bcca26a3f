//! report.json and report.md: each quantity of the paper next to ours, with the choices
//! behind ours.

use serde_json::{json, Map, Value};
use teleimp_experiment::scene::{Choices, Weight};

use teleimp_experiment::paper2::Paper2;

use teleimp_experiment::paper1::Paper1;

use super::Experiment1;

/// One row of report.md.
struct Row {
    quantity: String,
    paper: String,
    ours: String,
    behind: String,
}

pub struct Report {
    json: Map<String, Value>,
    rows: Vec<Row>,
    choices: Choices,
}

impl Report {
    pub fn new(c: &Choices) -> Self {
        let mut json = Map::new();
        json.insert("choices".into(), super::choices_json(c));
        Self {
            json,
            rows: Vec::new(),
            choices: c.clone(),
        }
    }

    fn row(&mut self, quantity: &str, paper: &str, ours: String, behind: String) {
        self.rows.push(Row {
            quantity: quantity.into(),
            paper: paper.into(),
            ours,
            behind,
        });
    }

    pub fn experiment_1(&mut self, e: &Experiment1) {
        let s = &e.printed.summary;
        let w = &e.weighted.summary;
        let c = &self.choices.clone();
        for (k, v) in [
            ("c_g_reduction_percent", json!(s.c_g_reduction_percent)),
            (
                "stiffness_error_reduction_percent",
                json!(s.stiffness_error_reduction_percent),
            ),
            (
                "stiffness_error_reduction_weighted_percent",
                json!(w.stiffness_error_reduction_percent),
            ),
            ("posture_a", json!(s.posture_a)),
            ("posture_b", json!(s.posture_b)),
            ("posture_c", json!(s.posture_c)),
            ("experiment_1", json!(s)),
            ("experiment_1_weighted_norm", json!(w)),
        ] {
            self.json.insert(k.into(), v);
        }
        let w_name = match c.w {
            Weight::Identity => "W = I",
            Weight::InverseTorqueSquared => "W = diag(1/tau_max^2)",
        };
        self.row(
            "C_g reduction, A to B (exp. 1)",
            "about 22 %",
            format!("{:.1} %", s.c_g_reduction_percent),
            format!(
                "{w_name}, payload {} kg, A = {} rad of self-motion from robot-sim's start \
                 posture (peg 5 cm above the hole), alpha {}, min-effort on at {} s",
                c.payload_kg, c.swivel_rad, c.alpha, c.min_effort_on_s
            ),
        );
        self.row(
            "Stiffness error reduction, CMS-CDS at C against CMS alone (eq. 15 norm as printed)",
            "11.2 %",
            format!("{:.1} %", s.stiffness_error_reduction_percent),
            "K_h = blkdiag(R diag(900, 500, 1400) R^T N/m, 20 I Nm/rad), R of roll 0.3, pitch \
             -0.4, yaw 0.7 rad; CMS alone: the same run without redundancy control (the robot \
             left at A, k_cms fitted), both at the end of the run"
                .into(),
        );
        self.row(
            "Same, vect() blocks weighted 1/1000, 1/100, 1/20 (the shipped solver's norm)",
            "-",
            format!("{:.1} %", w.stiffness_error_reduction_percent),
            "the same run, CMS-CDS descending the weighted norm".into(),
        );
        self.row(
            "Stiffness error reduction against CMS alone at B (static)",
            "-",
            format!("{:.1} %", s.stiffness_error_reduction_vs_b_percent),
            "K_s as engaged at A, k_cms fitted at B".into(),
        );
        self.row(
            "Interaction force from / handover",
            "forces from t = 7.7 s",
            format!(
                "first contact {:.2} s, xi from 0 at {:.2} s to 1 at {:.2} s, peak |F| {:.1} N",
                s.contact_s, s.switch_start_s, s.switch_done_s, s.peak_force_n
            ),
            format!(
                "the operator brings the peg to {} mm above the hole from {} s in {} s, \
                 holds {} s, presses {} mm past the bottom in {} s; F_0 {} N, F_c {} N",
                c.approach_clearance_m * 1e3,
                c.press_start_s,
                c.approach_s,
                c.settle_s,
                c.press_past_bottom_m * 1e3,
                c.press_duration_s,
                c.f_0,
                c.f_c
            ),
        );
        self.row(
            "Largest rise of the stiffness error once xi = 1",
            "-",
            format!("{:.1e}", s.stiffness_error_max_rise_after_switch),
            "cycle to cycle, in the printed norm".into(),
        );
        self.row(
            "Joint limits",
            "-",
            if s.inside_limits && w.inside_limits {
                "every command inside".into()
            } else {
                "a command left them".into()
            },
            "both solvers keep 0.05 rad off every limit".into(),
        );
    }

    pub fn experiment_2(&mut self, e: &Paper2) {
        let sei = |s: &[f64; 4]| json!({ "x": s[0], "y": s[1], "z": s[2], "mean": s[3] });
        for (k, v) in [
            (
                "sei",
                json!({
                    "cartesian": sei(&e.cartesian.sei),
                    "cms_cds": sei(&e.cms_cds.sei),
                    "cms_only": sei(&e.cms_only.sei),
                }),
            ),
            (
                "force_rms_difference_percent_of_peak",
                json!(e.force_rms_difference_percent_of_peak),
            ),
            (
                "experiment_2",
                json!({
                    "peak_force_cartesian_n": e.peak_force_cartesian_n,
                    "force_rms_difference_in_contact_percent_of_peak":
                        e.force_rms_difference_in_contact_percent_of_peak,
                    "sei_whole_graph": sei(&e.graph.sei),
                    "graph_free_motion_k_cms_off_fit_percent":
                        e.graph_free_motion_k_cms_off_fit_percent,
                    "probe_joint_stiffness": e.probe_joint_stiffness,
                    "probe_cartesian": e.probe_cartesian,
                    "seconds": teleimp_experiment::paper2::SECONDS,
                }),
            ),
        ] {
            self.json.insert(k.into(), v);
        }
        let f = |s: &[f64; 4]| {
            format!(
                "x {:.3}, y {:.3}, z {:.3}, mean {:.3}",
                s[0], s[1], s[2], s[3]
            )
        };
        let seed = self.choices.operator_seed;
        self.row(
            "SEI (eq. 18), Cartesian",
            "smallest (fig. 4)",
            f(&e.cartesian.sei),
            "its realised stiffness is the K_h it commands, one estimate (1 ms) late".into(),
        );
        self.row(
            "SEI, CMS-CDS",
            "between (fig. 4)",
            f(&e.cms_cds.sei),
            format!(
                "(J K_c^-1 J^T)^-1 at the measured posture for the K_c sent, every ms of the {} s \
                 run; simulated operator {seed}; CMS-CDS alone from A, descending the {} norm; \
                 over 30 operators: `teleimp experiment sensitivity`",
                teleimp_experiment::paper2::SECONDS,
                match self.choices.norm {
                    teleimp_experiment::scene::Norm::Printed => "printed",
                    teleimp_experiment::scene::Norm::Weighted => "weighted",
                }
            ),
        );
        self.row(
            "SEI, CMS only",
            "largest (fig. 4)",
            f(&e.cms_only.sei),
            "cms-cds-solver's cms-only variant, min-effort off".into(),
        );
        self.row(
            "Force RMS difference, Cartesian vs CMS-CDS",
            "comparable",
            format!(
                "{:.1} % of the peak {:.1} N over the run; {:.1} % while in contact",
                e.force_rms_difference_percent_of_peak,
                e.peak_force_cartesian_n,
                e.force_rms_difference_in_contact_percent_of_peak
            ),
            "|F_cartesian - F_cms_cds| every 10 ms (contact: |F| above 0.5 N in either)".into(),
        );
        self.row(
            "k_cms in free motion, whole graph",
            "the CMS part always tracks the human",
            format!(
                "at most {:.1} % off CMS alone's fit while xi = 0",
                e.graph_free_motion_k_cms_off_fit_percent
            ),
            "min-effort's q_e is sent, so CMS-CDS fits k_dot to none of its self-motion (the \
             share of q_c in the command, from fri-bridge)"
                .into(),
        );
        self.row(
            "Realised stiffness checked by pushing the robot",
            "-",
            format!(
                "(J K_c^-1 J^T)^-1 {:.1} %, Cartesian {:.1} % off the computed translational stiffness",
                100.0 * e.probe_joint_stiffness.relative_difference,
                100.0 * e.probe_cartesian.relative_difference
            ),
            format!(
                "{} N along x, y, z in turn at posture A with mid-run K_h held",
                e.probe_joint_stiffness.push_n
            ),
        );
    }

    pub fn relaxed(&mut self, full: &Paper1, relaxed: &Paper1) {
        let (a, b) = (&full.summary, &relaxed.summary);
        for (k, v) in [
            ("c_g_reduction_percent", json!(a.c_g_reduction_percent)),
            (
                "stiffness_error_reduction_percent",
                json!(a.stiffness_error_reduction_percent),
            ),
            (
                "relaxed_c_g_reduction_percent",
                json!(b.c_g_reduction_percent),
            ),
            (
                "relaxed_stiffness_error_reduction_percent",
                json!(b.stiffness_error_reduction_percent),
            ),
            ("experiment_1", json!(a)),
            ("experiment_1_relaxed", json!(b)),
        ] {
            self.json.insert(k.into(), v);
        }
        self.row(
            "C_g reduction, A to B",
            "about 22 % (1 DoF)",
            format!(
                "1 DoF {:.1} %, peg axis free {:.1} %",
                a.c_g_reduction_percent, b.c_g_reduction_percent
            ),
            "experiment 1's scenario; the relaxed task holds the flange position and the peg's \
             axis direction (rotation about the axis free: 2 DoF of redundancy). The peg's axis \
             is joint 7's: turning about it moves no mass off the axis and leaves J at the \
             flange as it is, so the second DoF changes neither C_g nor K_real"
                .into(),
        );
        self.row(
            "Stiffness error reduction, CMS-CDS at C against CMS alone (printed norm)",
            "11.2 % (1 DoF)",
            format!(
                "1 DoF {:.1} %, peg axis free {:.1} %",
                a.stiffness_error_reduction_percent, b.stiffness_error_reduction_percent
            ),
            format!(
                "CMS alone is the same run without redundancy control in both; over the last \
                 5 s of the {} s run the error still fell by {:.1} % (1 DoF) and {:.1} % (axis \
                 free)",
                self.choices.seconds,
                a.stiffness_error_last_5s_drop_percent,
                b.stiffness_error_last_5s_drop_percent
            ),
        );
        self.row(
            "Joint limits, error rise after the switch",
            "-",
            format!(
                "1 DoF: {}, {:.1e}; axis free: {}, {:.1e}",
                if a.inside_limits { "inside" } else { "left" },
                a.stiffness_error_max_rise_after_switch,
                if b.inside_limits { "inside" } else { "left" },
                b.stiffness_error_max_rise_after_switch
            ),
            "every command; the largest cycle-to-cycle rise once xi = 1".into(),
        );
    }

    pub fn json(&self) -> String {
        let mut s = serde_json::to_string_pretty(&Value::Object(self.json.clone()))
            .expect("a report is JSON");
        s.push('\n');
        s
    }

    pub fn markdown(&self) -> String {
        let mut out = String::from(
            "# teleimp: the paper's section IV, reproduced\n\n\
             Every value the paper does not give is a CHOICE, listed beside the result and in \
             report.json (`choices`).\n\n\
             | quantity | paper | ours | the choices behind ours |\n|---|---|---|---|\n",
        );
        // A '|' inside a cell (|F|) would end it.
        let cell = |s: &str| s.replace('|', "\\|");
        for r in &self.rows {
            out.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                cell(&r.quantity),
                cell(&r.paper),
                cell(&r.ours),
                cell(&r.behind)
            ));
        }
        out
    }
}

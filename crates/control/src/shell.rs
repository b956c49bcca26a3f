//! The solver shell: what both null-space solvers do around their step at every
//! robot/state, the same in the solver processes, the lock-step experiments and
//! `teleimp rerun`.
//!
//! One [`SolverShell::on_state`] per robot/state, with the motion-capture frames that
//! arrived since the last:
//!
//! 1. **Engage.** Nothing is stepped unless the state says the solvers run (command mode,
//!    every drive powered, the mode asked for, the bridge engaged); when they run again
//!    the solver engages at q_cmd and the operator's reference anchors anew at the
//!    *measured* flange pose, so a braked or lagging arm is not pulled back to where the
//!    command was, and the operator's motion meanwhile never reaches the robot as a step.
//! 2. **Limits.** A q_cmd outside the model's joint limits (or not finite) is skipped.
//! 3. **Reference.** The frames feed the operator's reference
//!    ([`crate::reference::SolverReference`]); with no frame for `hold_after_ns` (the
//!    operator's site silent) the flange is held where it is measured.
//! 4. **Brake.** For `hold_brake_ns` from the hold's start the target is the measured q of
//!    that moment, at once: CLIK from q_cmd, which a soft robot trails by a centimetre at
//!    speed, would bring the command back over tens of ticks while the stiffness rises,
//!    pulling the robot on meanwhile. After it CLIK holds the flange there.
//! 5. **Step.** The solver steps from q_cmd toward the desired flange pose over dt.
//!
//! Time is the caller's (`now_ns`: when it was woken for the state), so the shell is a pure
//! function of its inputs and a recorded session re-runs to the bit. Not for I/O: the
//! caller reads the samples and publishes the [`Target`].

use nalgebra::Isometry3;
use teleimp_robot_model::{forward_kinematics, frame_pose, LwrData, LwrModel};

use crate::reference::{Registration, SolverReference};
use crate::V7;

/// One step's result, as the target carries it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Step {
    pub q: V7,
    pub qdot: V7,
    pub cost: f64,
    pub k_cms: f64,
    pub joint_stiffness: [f64; 7],
    pub stiffness_error: f64,
    /// ||K_h - K_real||_F / ||K_h||_F (the per-joint variant; 0 where not computed).
    pub relative_error: f64,
    /// A step with part of the controller frozen (near a singularity).
    pub frozen: bool,
}

pub use crate::At;

/// A null-space solver as the shell drives it.
pub trait Solver {
    /// The solvers run again at q (q_cmd): false if the solver cannot run there (tried
    /// again at the next state).
    fn engage(&mut self, model: &LwrModel, data: &mut LwrData, q: &V7) -> bool;
    /// The solvers stopped running.
    fn disengage(&mut self) {}
    /// One step from q toward x_d over dt; None if there is none (skipped).
    fn step(&mut self, at: At<'_>) -> Option<Step>;
}

/// What the shell reads of one robot/state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateView {
    /// Whether the solvers run (`RobotState::solvers_run`).
    pub run: bool,
    /// Measured joints, rad.
    pub q: [f64; 7],
    /// The command the next step starts from, rad.
    pub q_cmd: [f64; 7],
}

/// The shell's choices, from the solver's `[reference]` table and period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShellConfig {
    pub registration: Registration,
    /// No frame for this long: the flange is held, ns.
    pub hold_after_ns: u64,
    /// The joint target is the measured q for this long from the hold's start, ns.
    pub hold_brake_ns: u64,
    /// The control period, s.
    pub dt: f64,
}

impl ShellConfig {
    /// From a validated `[reference]` table and period (the key and reason if invalid).
    pub fn new(
        reference: &crate::reference::ReferenceConfig,
        dt: f64,
    ) -> Result<Self, (&'static str, String)> {
        Ok(Self {
            registration: reference.registration()?,
            hold_after_ns: (reference.hold_after_ms * 1e6) as u64,
            hold_brake_ns: (reference.hold_brake_ms * 1e6) as u64,
            dt,
        })
    }
}

/// The target of one state: the joint target (the brake's, or the step's) and the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub q: V7,
    pub qdot: V7,
    pub step: Step,
}

/// What one state gave. Returned by value once per state and never stored in bulk: a box
/// would allocate on the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Outcome {
    /// The solvers do not run: nothing published.
    Idle,
    /// No target this state (out of limits, not engaged, no step): counted.
    Skipped,
    Target(Target),
}

/// The shell's counts, as the solver processes report them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ShellCounts {
    pub steps: u64,
    pub skipped: u64,
    pub frozen: u64,
    /// Holds begun, whether one is on, and the states held.
    pub holds: u64,
    pub holding: bool,
    pub held_ticks: u64,
}

/// The shell around solver `S`: data and decisions kept apart from the model.
pub struct SolverShell<S> {
    solver: S,
    model: LwrModel,
    data: LwrData,
    cfg: ShellConfig,
    limits: (V7, V7),
    reference: SolverReference,
    /// The newest frame's arrival, or when the solvers began to run (0: not running).
    last_frame_ns: u64,
    /// The measured q when the hold began and when: the joint target while braking.
    held_q: Option<(V7, u64)>,
    counts: ShellCounts,
}

impl<S: Solver> SolverShell<S> {
    pub fn new(model: LwrModel, solver: S, cfg: ShellConfig) -> Self {
        Self {
            solver,
            limits: (model.lower_limits(), model.upper_limits()),
            model,
            data: LwrData::default(),
            reference: SolverReference::new(cfg.registration),
            cfg,
            last_frame_ns: 0,
            held_q: None,
            counts: ShellCounts::default(),
        }
    }

    pub fn solver(&self) -> &S {
        &self.solver
    }

    /// The solver, to give it this state's other inputs before [`SolverShell::on_state`].
    pub fn solver_mut(&mut self) -> &mut S {
        &mut self.solver
    }

    pub fn model(&self) -> &LwrModel {
        &self.model
    }

    pub fn counts(&self) -> ShellCounts {
        self.counts
    }

    /// The anchor, once the solvers run.
    pub fn anchor(&self) -> Option<Isometry3<f64>> {
        self.reference.anchored()
    }

    /// The desired flange pose of the last step (None before the anchor).
    pub fn x_d(&self) -> Option<Isometry3<f64>> {
        self.reference.x_d()
    }

    /// One robot/state, woken at `now_ns`. `frames` is called exactly once with a feed for
    /// the motion-capture frames that arrived since the last state (wrist pose row-major,
    /// whether the wrist was seen) and returns how many it fed; its error is returned.
    pub fn on_state<E>(
        &mut self,
        now_ns: u64,
        s: &StateView,
        frames: impl FnOnce(&mut dyn FnMut(&[f64; 16], bool)) -> Result<usize, E>,
    ) -> Result<Outcome, E> {
        if !s.run {
            frames(&mut |_, _| {})?;
            self.solver.disengage();
            self.reference.disengage();
            (self.last_frame_ns, self.held_q, self.counts.holding) = (0, None, false);
            return Ok(Outcome::Idle);
        }
        let q = V7::from(s.q_cmd);
        let q_msr = V7::from(s.q);
        let (lower, upper) = &self.limits;
        let inside = (0..7).all(|i| q[i].is_finite() && q[i] >= lower[i] && q[i] <= upper[i]);
        let (model, data, solver) = (&self.model, &mut self.data, &mut self.solver);
        let engaged = inside
            && self
                .reference
                .anchor(|| {
                    solver.engage(model, data, &q).then(|| {
                        forward_kinematics(model, data, &q_msr);
                        frame_pose(model, data, model.tip)
                    })
                })
                .is_some();
        // Before the anchor the reference ignores frames; they are used up either way.
        let reference = &mut self.reference;
        let fed = frames(&mut |pose, seen| reference.feed(pose, seen))?;
        if !engaged {
            self.counts.skipped += 1;
            return Ok(Outcome::Skipped);
        }
        if fed > 0 || self.last_frame_ns == 0 {
            self.last_frame_ns = now_ns;
        }
        if !reference.holding()
            && now_ns.saturating_sub(self.last_frame_ns) > self.cfg.hold_after_ns
        {
            forward_kinematics(model, data, &q_msr);
            reference.hold(frame_pose(model, data, model.tip));
            self.held_q = Some((q_msr, now_ns));
            self.counts.holds += 1;
        }
        let brake_over = |&(_, t): &(V7, u64)| now_ns.saturating_sub(t) > self.cfg.hold_brake_ns;
        if !reference.holding() || self.held_q.as_ref().is_some_and(brake_over) {
            self.held_q = None;
        }
        self.counts.holding = reference.holding();
        self.counts.held_ticks += reference.holding() as u64;
        let Some(x_d) = reference.x_d() else {
            self.counts.skipped += 1;
            return Ok(Outcome::Skipped);
        };
        let at = At::new(model, data, &q, &x_d, self.cfg.dt);
        let Some(step) = self.solver.step(at) else {
            self.counts.skipped += 1;
            return Ok(Outcome::Skipped);
        };
        self.counts.steps += 1;
        self.counts.frozen += step.frozen as u64;
        let (q, qdot) = match self.held_q {
            Some((q_h, _)) => (q_h, V7::zeros()),
            None => (step.q, step.qdot),
        };
        Ok(Outcome::Target(Target { q, qdot, step }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::ReferenceConfig;

    const MS: u64 = 1_000_000;

    /// Steps q toward nothing: q + 1e-3 on joint 1; counts engagements.
    #[derive(Default)]
    struct Fake {
        engaged: u32,
        refuse: bool,
    }

    impl Solver for Fake {
        fn engage(&mut self, _: &LwrModel, _: &mut LwrData, _: &V7) -> bool {
            self.engaged += 1;
            !self.refuse
        }
        fn step(&mut self, at: At<'_>) -> Option<Step> {
            let mut q = *at.q;
            q[0] += 1e-3;
            Some(Step {
                q,
                qdot: V7::repeat(1.0),
                ..Step::default()
            })
        }
    }

    fn shell() -> SolverShell<Fake> {
        let cfg = ShellConfig::new(&ReferenceConfig::default(), 0.001).unwrap();
        SolverShell::new(teleimp_robot_model::lwr4plus(), Fake::default(), cfg)
    }

    const Q: [f64; 7] = [0.1, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0];

    fn state(run: bool, q: [f64; 7], q_cmd: [f64; 7]) -> StateView {
        StateView { run, q, q_cmd }
    }

    fn wrist(x: f64) -> [f64; 16] {
        [
            1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ]
    }

    /// One state with `n` frames of the wrist at x.
    fn on(sh: &mut SolverShell<Fake>, now: u64, s: &StateView, frames: &[f64]) -> (Outcome, usize) {
        let mut calls = 0;
        let out = sh
            .on_state(now, s, |feed| {
                calls += 1;
                frames.iter().for_each(|&x| feed(&wrist(x), true));
                Ok::<_, ()>(frames.len())
            })
            .unwrap();
        (out, calls)
    }

    fn flange(q: &[f64; 7]) -> Isometry3<f64> {
        let (m, mut d) = (teleimp_robot_model::lwr4plus(), LwrData::default());
        forward_kinematics(&m, &mut d, &V7::from(*q));
        frame_pose(&m, &d, m.tip)
    }

    #[test]
    fn idle_until_the_solvers_run_and_the_frames_are_used_up_either_way() {
        let mut sh = shell();
        assert_eq!(
            on(&mut sh, MS, &state(false, Q, Q), &[0.0]),
            (Outcome::Idle, 1)
        );
        assert_eq!(sh.solver().engaged, 0);
        assert!(sh.anchor().is_none());
        let (out, calls) = on(&mut sh, 2 * MS, &state(true, Q, Q), &[]);
        assert!(matches!(out, Outcome::Target(_)) && calls == 1);
        assert_eq!(sh.solver().engaged, 1);
    }

    #[test]
    fn the_anchor_is_the_measured_flange_and_is_taken_anew_each_time_the_solvers_run() {
        let mut sh = shell();
        let mut q_msr = Q;
        q_msr[1] += 0.05;
        on(&mut sh, MS, &state(true, q_msr, Q), &[]);
        let a = sh.anchor().unwrap();
        assert!((a.translation.vector - flange(&q_msr).translation.vector).norm() < 1e-12);
        assert!((a.translation.vector - flange(&Q).translation.vector).norm() > 1e-3);
        on(&mut sh, 2 * MS, &state(false, Q, Q), &[]);
        assert!(sh.anchor().is_none());
        on(&mut sh, 3 * MS, &state(true, Q, Q), &[]);
        let b = sh.anchor().unwrap();
        assert!((b.translation.vector - flange(&Q).translation.vector).norm() < 1e-12);
        assert_eq!(sh.solver().engaged, 2);
    }

    #[test]
    fn a_command_outside_the_joint_limits_or_a_refused_engagement_is_skipped() {
        let mut sh = shell();
        let mut far = Q;
        far[3] = 3.0;
        assert_eq!(
            on(&mut sh, MS, &state(true, Q, far), &[]).0,
            Outcome::Skipped
        );
        far[3] = f64::NAN;
        assert_eq!(
            on(&mut sh, 2 * MS, &state(true, Q, far), &[]).0,
            Outcome::Skipped
        );
        assert_eq!(sh.solver().engaged, 0);
        sh.solver_mut().refuse = true;
        assert_eq!(
            on(&mut sh, 3 * MS, &state(true, Q, Q), &[]).0,
            Outcome::Skipped
        );
        assert_eq!(sh.counts().skipped, 3);
        assert!(sh.anchor().is_none());
    }

    /// Frames every 5 ms, then none: after hold_after_ms (100) the hold, the measured q
    /// as the target for hold_brake_ms (100), then the step's again; a frame ends the hold.
    #[test]
    fn a_silent_operator_holds_brakes_at_the_measured_q_then_resumes() {
        let mut sh = shell();
        let mut q_msr = Q;
        q_msr[0] -= 0.01;
        let s = state(true, q_msr, Q);
        let (mut now, mut silent_from) = (0, 0);
        for k in 0..50 {
            now += MS;
            let frames: &[f64] = if k % 5 == 0 { &[0.0] } else { &[] };
            if k % 5 == 0 {
                silent_from = now;
            }
            let (out, _) = on(&mut sh, now, &s, frames);
            let Outcome::Target(t) = out else {
                panic!("{out:?}")
            };
            assert_eq!(t.q[0], Q[0] + 1e-3);
        }
        let mut first_held = None;
        for _ in 0..400 {
            now += MS;
            let Outcome::Target(t) = on(&mut sh, now, &s, &[]).0 else {
                panic!()
            };
            let held = sh.counts().holding;
            if held && first_held.is_none() {
                first_held = Some(now);
            }
            let braking = first_held.is_some_and(|t0| now - t0 <= 100 * MS);
            if braking {
                assert_eq!((t.q, t.qdot), (V7::from(q_msr), V7::zeros()));
            } else {
                assert_eq!(t.q[0], Q[0] + 1e-3);
            }
        }
        let t0 = first_held.expect("held");
        assert!(t0 - silent_from > 100 * MS && t0 - silent_from <= 101 * MS);
        assert_eq!(sh.counts().holds, 1);
        let x_held = sh.x_d().unwrap();
        assert!((x_held.translation.vector - flange(&q_msr).translation.vector).norm() < 1e-12);
        now += MS;
        on(&mut sh, now, &s, &[0.3]);
        assert!(!sh.counts().holding);
        // Resumed from the held pose, without a step to the wrist's 0.3 m.
        let x = sh.x_d().unwrap();
        assert!((x.translation.vector - x_held.translation.vector).norm() < 1e-9);
    }

    #[test]
    fn two_shells_given_the_same_inputs_give_the_same_targets_to_the_bit() {
        let (mut a, mut b) = (shell(), shell());
        for k in 0..300u64 {
            let mut q = Q;
            q[2] = (k as f64 * 1e-3).sin() * 0.1;
            let s = state(k % 97 != 0, q, Q);
            let frames: Vec<f64> = (0..(k % 3) as usize).map(|i| i as f64 * 1e-3).collect();
            assert_eq!(
                on(&mut a, k * MS, &s, &frames),
                on(&mut b, k * MS, &s, &frames)
            );
        }
        assert_eq!(a.counts(), b.counts());
    }
}

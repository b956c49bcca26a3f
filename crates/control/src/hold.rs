//! The human stiffness K_h a controller tracks when the operator's site may go silent: the
//! estimate while estimates arrive (before the first, the start stiffness); after
//! `hold_after_ns` without one (the link between the sites lost, the estimator stopped),
//! the configured safe stiffness, stiff enough to stop a robot that was moving softly; the
//! way there blended over `hold_blend_ns` (short: the robot is braking) and the way back
//! over `resume_blend_ns`, so that neither the loss nor the return steps K_h (and
//! K_c = k_cms K_s after it).
//!
//! The blend is the convex combination (1 - s) K_from + s K_to with s a smoothstep of the
//! time since the change: symmetric positive definite all the way, with a derivative
//! K_h_dot that is the combination's own.

use nalgebra::Matrix6;

type M6 = Matrix6<f64>;

/// Where K_h comes from now.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// No estimate yet: the start stiffness, not a hold (nothing was lost).
    Start,
    Live,
    Held,
}

#[derive(Debug, Clone)]
pub struct KhHold {
    safe: M6,
    hold_after_ns: u64,
    hold_blend_ns: u64,
    resume_blend_ns: u64,
    /// The blend of the current phase change.
    blend_ns: u64,
    phase: Phase,
    /// The K_h in use when the phase changed, and when.
    from: M6,
    since_ns: u64,
    last_estimate_ns: u64,
    estimate: M6,
    estimate_dot: M6,
    /// The K_h last returned.
    current: M6,
    /// The safe share last returned, and at the phase change.
    safe_share: f64,
    from_share: f64,
    holds: u64,
}

/// What [`KhHold::update`] gives: the K_h to track and its derivative.
///
/// `safe_share` is how much of the safe side is in use (0: the estimates only, 1: the safe
/// stiffness only), for a joint stiffness blended the same way (cms-cds-solver's
/// hold_joint_stiffness: k_cms follows K_h only as fast as CDS lets it, too slowly to stop
/// a robot that was moving softly).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracked {
    pub k_h: M6,
    pub k_h_dot: M6,
    /// The safe stiffness is (being blended) in use because estimates stopped.
    pub holding: bool,
    pub safe_share: f64,
}

impl KhHold {
    pub fn new(
        start: M6,
        safe: M6,
        hold_after_ns: u64,
        hold_blend_ns: u64,
        resume_blend_ns: u64,
    ) -> Self {
        Self {
            safe,
            hold_after_ns,
            hold_blend_ns: hold_blend_ns.max(1),
            resume_blend_ns: resume_blend_ns.max(1),
            blend_ns: 1,
            phase: Phase::Start,
            from: start,
            since_ns: 0,
            last_estimate_ns: 0,
            estimate: start,
            estimate_dot: M6::zeros(),
            current: start,
            safe_share: 0.0,
            from_share: 0.0,
            holds: 0,
        }
    }

    /// Holds begun so far.
    pub fn holds(&self) -> u64 {
        self.holds
    }

    /// Whether the safe stiffness is in use because estimates stopped.
    pub fn holding(&self) -> bool {
        self.phase == Phase::Held
    }

    /// The safe share of the last update ([`Tracked::safe_share`]).
    pub fn safe_share(&self) -> f64 {
        self.safe_share
    }

    /// The K_h to track at `now_ns`, given this tick's new estimate (K_h, K_h_dot) if one
    /// came.
    pub fn update(&mut self, now_ns: u64, estimate: Option<(M6, M6)>) -> Tracked {
        if let Some((k, k_dot)) = estimate {
            (self.estimate, self.estimate_dot) = (k, k_dot);
            self.last_estimate_ns = now_ns;
            if self.phase != Phase::Live {
                self.change(Phase::Live, now_ns);
            }
        } else if self.phase == Phase::Live
            && now_ns.saturating_sub(self.last_estimate_ns) > self.hold_after_ns
        {
            self.change(Phase::Held, now_ns);
            self.holds += 1;
        }
        let (to, to_dot) = match self.phase {
            Phase::Start | Phase::Live => (self.estimate, self.estimate_dot),
            Phase::Held => (self.safe, M6::zeros()),
        };
        let t = (now_ns.saturating_sub(self.since_ns) as f64 / self.blend_ns as f64).min(1.0);
        let (s, s_dot) = (
            t * t * (3.0 - 2.0 * t),
            6.0 * t * (1.0 - t) * 1e9 / self.blend_ns as f64,
        );
        let k_h = self.from * (1.0 - s) + to * s;
        let k_h_dot = to_dot * s + (to - self.from) * s_dot;
        self.current = k_h;
        self.safe_share = match self.phase {
            Phase::Held => self.from_share + (1.0 - self.from_share) * s,
            Phase::Live => self.from_share * (1.0 - s),
            Phase::Start => 0.0,
        };
        Tracked {
            k_h,
            k_h_dot,
            holding: self.holding(),
            safe_share: self.safe_share,
        }
    }

    fn change(&mut self, phase: Phase, now_ns: u64) {
        // The first estimate replaces the start stiffness at once: nothing is controlled
        // before command mode, and the live graph starts with estimates.
        let from_start = self.phase == Phase::Start;
        self.from = if from_start {
            self.estimate
        } else {
            self.current
        };
        self.from_share = self.safe_share;
        self.phase = phase;
        self.since_ns = now_ns;
        // From the start there is nothing to blend: the estimates after the first are used
        // as they come (a blend from the first would lag them by resume_blend_ns).
        self.blend_ns = if phase == Phase::Held {
            self.hold_blend_ns
        } else if from_start {
            1
        } else {
            self.resume_blend_ns
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn diag(t: f64, r: f64) -> M6 {
        M6::from_diagonal(&nalgebra::Vector6::new(t, t, t, r, r, r))
    }

    /// The first estimate ends the start at once, and the ones after it pass unblended:
    /// the blend from the first estimate lagged K_h for resume_blend_ns.
    #[test]
    fn estimates_after_the_first_pass_through_unblended() {
        let (start, safe) = (diag(800.0, 20.0), diag(3000.0, 60.0));
        let mut h = KhHold::new(start, safe, 100 * MS, 50 * MS, 500 * MS);
        assert_eq!(
            h.update(5 * MS, Some((diag(900.0, 20.0), M6::zeros()))).k_h,
            diag(900.0, 20.0)
        );
        let rate = diag(1.0, 0.0);
        let t = h.update(6 * MS, Some((diag(1500.0, 30.0), rate)));
        assert_eq!((t.k_h, t.k_h_dot), (diag(1500.0, 30.0), rate));
    }

    #[test]
    fn estimates_pass_through_and_a_silence_blends_to_the_safe_stiffness_and_back() {
        let (start, safe, live) = (diag(800.0, 20.0), diag(3000.0, 60.0), diag(1200.0, 20.0));
        let mut h = KhHold::new(start, safe, 100 * MS, 50 * MS, 500 * MS);
        assert_eq!(h.update(0, None).k_h, start);
        let mut now = 1_000 * MS;
        // The first estimate is used as it is.
        assert_eq!(h.update(now, Some((live, M6::zeros()))).k_h, live);
        let mut last = live;
        let mut largest_step = 0.0f64;
        let mut step = |k: M6, last: &mut M6| {
            largest_step = largest_step.max((k - *last).amax());
            *last = k;
        };
        for _ in 0..100 {
            now += MS;
            let t = h.update(now, Some((live, M6::zeros())));
            assert!(!t.holding);
            step(t.k_h, &mut last);
        }
        // Silent: 100 ms still the estimate, then the blend to the safe stiffness.
        for i in 0..1000 {
            now += MS;
            let t = h.update(now, None);
            assert_eq!(t.holding, i >= 100, "{i}");
            assert!(t.k_h.symmetric_eigenvalues().min() > 0.0);
            step(t.k_h, &mut last);
        }
        assert_eq!(h.holds(), 1);
        assert!((last - safe).amax() < 1e-9);
        assert_eq!(h.update(now, None).safe_share, 1.0);
        // Back: blended to the estimate again.
        for _ in 0..600 {
            now += MS;
            let t = h.update(now, Some((live, M6::zeros())));
            assert!(!t.holding);
            step(t.k_h, &mut last);
        }
        assert!((last - live).amax() < 1e-9);
        assert_eq!(h.update(now, Some((live, M6::zeros()))).safe_share, 0.0);
        // 1800 N/m over 50 ms with a smoothstep: at most 1.5 x 1800 / 50 per ms; back over
        // 500 ms a tenth of that.
        assert!(largest_step < 54.5, "{largest_step}");
    }

    #[test]
    fn the_derivative_is_the_blends_own() {
        let (safe, live) = (diag(3000.0, 60.0), diag(1200.0, 20.0));
        let mut h = KhHold::new(live, safe, 10 * MS, 200 * MS, 200 * MS);
        h.update(0, Some((live, M6::zeros())));
        let mut now = 11 * MS;
        h.update(now, None);
        for _ in 0..150 {
            let a = h.update(now, None);
            now += MS;
            let b = h.update(now, None);
            let fd = (b.k_h - a.k_h) / 1e-3;
            assert!((fd - (a.k_h_dot + b.k_h_dot) / 2.0).amax() < 1e-2 * (1.0 + fd.amax()));
        }
    }
}

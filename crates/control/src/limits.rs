//! Joint limits for the null-space motion of both solvers (CHOICE: the paper's redundancy
//! resolution has no limit term). The task's own motion is left whole (the flange comes
//! first); only the null-space part is shortened, so the self-motion stops at the margin
//! instead of running a joint past its limit.

use crate::V7;

/// Distance kept from every joint limit by the null-space motion, rad (CHOICE, ~3 deg).
pub const LIMIT_MARGIN: f64 = 0.05;

/// The largest share s in [0, 1] of `null_step` such that q + (motion + s null_step) dt
/// keeps every joint at least [`LIMIT_MARGIN`] inside [lower, upper]. A joint already
/// within the margin allows no null-space step that moves it further out, and any that
/// moves it back in.
pub fn null_space_share(
    q: &V7,
    motion: &V7,
    null_step: &V7,
    lower: &V7,
    upper: &V7,
    dt: f64,
) -> f64 {
    let mut share = 1.0f64;
    for i in 0..7 {
        let next = q[i] + motion[i] * dt;
        let step = null_step[i] * dt;
        let room = if step > 0.0 {
            upper[i] - LIMIT_MARGIN - next
        } else if step < 0.0 {
            next - (lower[i] + LIMIT_MARGIN)
        } else {
            continue;
        };
        share = share.min((room / step.abs()).max(0.0));
    }
    share
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_share_stops_the_null_step_at_the_margin() {
        let (lower, upper) = (V7::repeat(-1.0), V7::repeat(1.0));
        let zero = V7::zeros();
        let mut q = V7::zeros();
        q[2] = 1.0 - LIMIT_MARGIN - 0.001;
        let mut n = V7::zeros();
        n[2] = 4.0; // 4 rad/s for 1 ms: 0.004 rad, of which 0.001 is left
        let s = null_space_share(&q, &zero, &n, &lower, &upper, 0.001);
        assert!((s - 0.25).abs() < 1e-9, "{s}");
        // Beyond the margin: no step further out, a step back in is whole.
        q[2] = 1.0 - LIMIT_MARGIN / 2.0;
        assert_eq!(null_space_share(&q, &zero, &n, &lower, &upper, 0.001), 0.0);
        assert_eq!(null_space_share(&q, &zero, &-n, &lower, &upper, 0.001), 1.0);
        // Far from every limit: the whole step.
        assert_eq!(
            null_space_share(&zero, &zero, &V7::repeat(1.0), &lower, &upper, 0.001),
            1.0
        );
    }
}

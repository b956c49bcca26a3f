//! The priority-based soft switch (eq. 16-17): the interaction force decides how much of
//! the CMS-CDS command q_c replaces the minimum-effort command q_e.

use nalgebra::Vector3;

use crate::V7;
use teleimp_dsp::Biquad;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwitchParams {
    /// Below this force the command is exactly q_e (noise and accelerations), N.
    pub f_0: f64,
    /// Over this much more the command is exactly q_c, N.
    pub f_c: f64,
    /// Hysteresis of xi, as a fraction of its range (0: none).
    pub hysteresis: f64,
    /// Cutoff of the low-pass on the force, Hz, and the rate the switch runs at.
    pub cutoff_hz: f64,
    pub rate_hz: f64,
}

impl Default for SwitchParams {
    fn default() -> Self {
        Self {
            f_0: 2.0,
            f_c: 5.0,
            hysteresis: 0.05,
            cutoff_hz: 15.0,
            rate_hz: 1000.0,
        }
    }
}

/// The switch's state: the force filters and the last xi.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoftSwitch {
    pub params: SwitchParams,
    filters: [Biquad; 3],
    xi: f64,
    /// |F| after the low-pass (CHOICE: the Euclidean norm; the paper "integrates over all
    /// directions").
    pub f_i: f64,
}

impl SoftSwitch {
    pub fn new(params: SwitchParams) -> Self {
        let lp = Biquad::butterworth_lowpass(params.cutoff_hz, params.rate_hz);
        Self {
            params,
            filters: [lp; 3],
            xi: 0.0,
            f_i: 0.0,
        }
    }

    /// xi for the next force sample (eq. 17). FIX: uses |F_I|, so xi is continuous. The
    /// hysteresis is a play operator whose width vanishes at xi = 0 and xi = 1, so the
    /// command is exactly q_e below F_0 and exactly q_c above F_0 + F_c, and continuous.
    pub fn update(&mut self, force: &Vector3<f64>) -> f64 {
        let f = Vector3::from_fn(|i, _| self.filters[i].step(force[i]));
        self.f_i = f.norm();
        let p = &self.params;
        let raw = ((self.f_i - p.f_0) / p.f_c).clamp(0.0, 1.0);
        let width = p.hysteresis * 2.0 * raw.min(1.0 - raw);
        self.xi = self.xi.clamp(raw - width, raw + width).clamp(0.0, 1.0);
        self.xi
    }

    pub fn xi(&self) -> f64 {
        self.xi
    }
}

/// The blended command (eq. 16): q = (1 - xi) q_e + xi q_c.
pub fn blend(q_e: &V7, q_c: &V7, xi: f64) -> V7 {
    q_e * (1.0 - xi) + q_c * xi
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settled(params: SwitchParams, f: f64) -> f64 {
        let mut s = SoftSwitch::new(params);
        let mut xi = 0.0;
        for _ in 0..2000 {
            xi = s.update(&Vector3::new(f * 0.6, 0.0, f * 0.8));
        }
        xi
    }

    #[test]
    fn exact_ends_and_range() {
        let p = SwitchParams::default();
        assert_eq!(settled(p, 1.9), 0.0);
        assert_eq!(settled(p, 7.1), 1.0);
        let mid = settled(p, 4.5);
        assert!((mid - 0.5).abs() <= p.hysteresis + 1e-9, "{mid}");
        let q_e = V7::repeat(1.0);
        let q_c = V7::repeat(2.0);
        assert_eq!(blend(&q_e, &q_c, 0.0), q_e);
        assert_eq!(blend(&q_e, &q_c, 1.0), q_c);
    }

    #[test]
    fn continuous_for_a_continuous_force_with_hysteresis() {
        // A slow ramp up and down through the whole range: xi stays in [0, 1], changes by
        // small steps only, and lags on the way down (hysteresis).
        let mut s = SoftSwitch::new(SwitchParams::default());
        let (mut prev, mut max_step): (f64, f64) = (0.0, 0.0);
        let mut up = vec![];
        let mut down = vec![];
        for k in 0..20000 {
            let t = k as f64 / 10000.0;
            let f = if t < 1.0 { 10.0 * t } else { 10.0 * (2.0 - t) };
            let xi = s.update(&Vector3::new(0.0, f, 0.0));
            assert!((0.0..=1.0).contains(&xi));
            max_step = max_step.max((xi - prev).abs());
            prev = xi;
            if (f - 4.5).abs() < 0.01 {
                if t < 1.0 {
                    up.push(xi)
                } else {
                    down.push(xi)
                }
            }
        }
        assert!(max_step < 0.01, "xi jumped by {max_step}");
        let (u, d) = (
            up.iter().sum::<f64>() / up.len() as f64,
            down.iter().sum::<f64>() / down.len() as f64,
        );
        assert!(d > u, "no hysteresis: up {u}, down {d}");
    }
}

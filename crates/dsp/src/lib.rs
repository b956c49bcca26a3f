//! Second-order IIR sections (biquads) and the Butterworth designs teleimp filters with:
//! the EMG chain (band-pass, envelope), the soft switch's force and the teleoperation
//! reference. Bilinear transform with pre-warping, as scipy.signal.butter does.
//!
//! Not for anything but filtering: no allocation, no I/O.

use std::f64::consts::{PI, SQRT_2};

/// One biquad, direct form II transposed: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    pub b: [f64; 3],
    /// a1, a2 (a0 = 1).
    pub a: [f64; 2],
    z: [f64; 2],
}

impl Biquad {
    pub fn new(b: [f64; 3], a: [f64; 2]) -> Self {
        Self { b, a, z: [0.0; 2] }
    }

    /// 2nd-order Butterworth low-pass, cutoff `fc` Hz at sample rate `fs` Hz (fc < fs / 2).
    pub fn butterworth_lowpass(fc: f64, fs: f64) -> Self {
        let k = (PI * fc / fs).tan();
        let norm = 1.0 / (1.0 + SQRT_2 * k + k * k);
        let b0 = k * k * norm;
        Self::new(
            [b0, 2.0 * b0, b0],
            [
                2.0 * (k * k - 1.0) * norm,
                (1.0 - SQRT_2 * k + k * k) * norm,
            ],
        )
    }

    /// 2nd-order Butterworth high-pass.
    pub fn butterworth_highpass(fc: f64, fs: f64) -> Self {
        let k = (PI * fc / fs).tan();
        let norm = 1.0 / (1.0 + SQRT_2 * k + k * k);
        Self::new(
            [norm, -2.0 * norm, norm],
            [
                2.0 * (k * k - 1.0) * norm,
                (1.0 - SQRT_2 * k + k * k) * norm,
            ],
        )
    }

    /// Starts in the steady state of a constant input `x` (no transient from zero).
    pub fn reset(&mut self, x: f64) {
        let gain = (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[0] + self.a[1]);
        let y = gain * x;
        self.z[1] = self.b[2] * x - self.a[1] * y;
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
    }

    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// H(e^{j w}) at `f` Hz as (re, im), from the coefficients.
    pub fn response(&self, f: f64, fs: f64) -> (f64, f64) {
        let w = 2.0 * PI * f / fs;
        let (c1, s1, c2, s2) = (w.cos(), -w.sin(), (2.0 * w).cos(), -(2.0 * w).sin());
        let num = (
            self.b[0] + self.b[1] * c1 + self.b[2] * c2,
            self.b[1] * s1 + self.b[2] * s2,
        );
        let den = (
            1.0 + self.a[0] * c1 + self.a[1] * c2,
            self.a[0] * s1 + self.a[1] * s2,
        );
        let d = den.0 * den.0 + den.1 * den.1;
        (
            (num.0 * den.0 + num.1 * den.1) / d,
            (num.1 * den.0 - num.0 * den.1) / d,
        )
    }

    /// Group delay at `f` Hz, s: -d(phase)/d(omega), by a central difference of the phase.
    pub fn group_delay(&self, f: f64, fs: f64) -> f64 {
        let df = 1e-7 * fs;
        let phase = |f: f64| {
            let (re, im) = self.response(f, fs);
            im.atan2(re)
        };
        let mut dphi = phase(f + df) - phase(f - df);
        if dphi > PI {
            dphi -= 2.0 * PI;
        } else if dphi < -PI {
            dphi += 2.0 * PI;
        }
        -dphi / (2.0 * PI * 2.0 * df)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_state_reset_and_unity_dc_gain() {
        let mut lp = Biquad::butterworth_lowpass(15.0, 1000.0);
        lp.reset(3.0);
        for _ in 0..10 {
            assert!((lp.step(3.0) - 3.0).abs() < 1e-12);
        }
        let mut hp = Biquad::butterworth_highpass(20.0, 2000.0);
        hp.reset(5.0);
        assert!(hp.step(5.0).abs() < 1e-12);
    }

    #[test]
    fn simulated_gain_matches_the_analytic_response() {
        let fs = 2000.0;
        let mut f = Biquad::butterworth_highpass(20.0, fs);
        let (re, im) = f.response(40.0, fs);
        let expected = (re * re + im * im).sqrt();
        let mut peak: f64 = 0.0;
        for i in 0..8000 {
            let y = f.step((2.0 * PI * 40.0 * i as f64 / fs).sin());
            if i > 4000 {
                peak = peak.max(y.abs());
            }
        }
        assert!((peak - expected).abs() < 2e-3, "{peak} vs {expected}");
    }

    /// Steady-state gain at frequency f by simulation.
    fn gain(fc: f64, fs: f64, f: f64) -> f64 {
        let mut lp = Biquad::butterworth_lowpass(fc, fs);
        let n = (fs * 4.0) as usize;
        let mut peak: f64 = 0.0;
        for i in 0..n {
            let y = lp.step((2.0 * std::f64::consts::PI * f * i as f64 / fs).sin());
            if i > n / 2 {
                peak = peak.max(y.abs());
            }
        }
        peak
    }

    #[test]
    fn butterworth_gain_at_dc_cutoff_and_beyond() {
        assert!((gain(15.0, 1000.0, 0.5) - 1.0).abs() < 1e-3);
        // -3 dB at the cutoff.
        assert!((gain(15.0, 1000.0, 15.0) - std::f64::consts::FRAC_1_SQRT_2).abs() < 0.01);
        // -40 dB/decade: about 1/100 at ten times the cutoff (pre-warping makes it a bit less).
        let g = gain(15.0, 1000.0, 150.0);
        assert!(g < 0.012 && g > 0.008, "{g}");
    }

    #[test]
    fn reset_starts_in_steady_state_too() {
        let mut lp = Biquad::butterworth_lowpass(15.0, 1000.0);
        lp.reset(3.0);
        for _ in 0..10 {
            assert!((lp.step(3.0) - 3.0).abs() < 1e-12);
        }
    }
}

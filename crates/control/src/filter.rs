//! A second-order Butterworth low-pass (bilinear transform), for the interaction force of
//! the soft switch (15 Hz, eq. 16-17) and the teleoperation reference.

/// One biquad section, direct form II transposed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    b: [f64; 3],
    a: [f64; 2],
    z: [f64; 2],
}

impl LowPass {
    /// Butterworth low-pass with cutoff `fc` Hz at sample rate `fs` Hz (fc < fs / 2).
    pub fn butterworth(fc: f64, fs: f64) -> Self {
        let k = (std::f64::consts::PI * fc / fs).tan();
        let norm = 1.0 / (1.0 + std::f64::consts::SQRT_2 * k + k * k);
        let b0 = k * k * norm;
        Self {
            b: [b0, 2.0 * b0, b0],
            a: [
                2.0 * (k * k - 1.0) * norm,
                (1.0 - std::f64::consts::SQRT_2 * k + k * k) * norm,
            ],
            z: [0.0; 2],
        }
    }

    /// Starts the filter in steady state at `x` (no transient from zero).
    pub fn reset(&mut self, x: f64) {
        // Steady state: y = x; z1 = b1 x - a1 y + z2, z2 = b2 x - a2 y.
        self.z[1] = self.b[2] * x - self.a[1] * x;
        self.z[0] = self.b[1] * x - self.a[0] * x + self.z[1];
    }

    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[1] * y;
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steady-state gain at frequency f by simulation.
    fn gain(fc: f64, fs: f64, f: f64) -> f64 {
        let mut lp = LowPass::butterworth(fc, fs);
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
    fn reset_starts_in_steady_state() {
        let mut lp = LowPass::butterworth(15.0, 1000.0);
        lp.reset(3.0);
        for _ in 0..10 {
            assert!((lp.step(3.0) - 3.0).abs() < 1e-12);
        }
    }
}

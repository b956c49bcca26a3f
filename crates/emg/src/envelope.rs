//! The per-channel signal chain (EQUATIONS.md, EMG part).

use teleimp_dsp::Biquad;

use crate::N_EMG;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeConfig {
    pub rate_hz: f64,
    /// Band-pass edges, Hz.
    pub band_low_hz: f64,
    pub band_high_hz: f64,
    /// Envelope low-pass cutoff, Hz (group delay about 45 ms at 5 Hz).
    pub envelope_hz: f64,
    /// Maximum voluntary contraction of each channel, in envelope units.
    pub mvc: [f64; N_EMG],
}

impl Default for EnvelopeConfig {
    fn default() -> Self {
        Self {
            rate_hz: 2000.0,
            band_low_hz: 20.0,
            band_high_hz: 450.0,
            envelope_hz: 5.0,
            mvc: [1.0; N_EMG],
        }
    }
}

/// The filters of all channels.
#[derive(Debug, Clone)]
pub struct Envelope {
    pub config: EnvelopeConfig,
    high: [Biquad; N_EMG],
    low: [Biquad; N_EMG],
    env: [Biquad; N_EMG],
}

impl Envelope {
    pub fn new(config: EnvelopeConfig) -> Self {
        let fs = config.rate_hz;
        Self {
            high: [Biquad::butterworth_highpass(config.band_low_hz, fs); N_EMG],
            low: [Biquad::butterworth_lowpass(config.band_high_hz, fs); N_EMG],
            env: [Biquad::butterworth_lowpass(config.envelope_hz, fs); N_EMG],
            config,
        }
    }

    /// One raw sample of every channel -> (envelopes, activations P = envelope / MVC).
    /// Non-finite inputs count as 0 so one bad sample cannot poison the filters.
    pub fn step(&mut self, raw: &[f64; N_EMG]) -> ([f64; N_EMG], [f64; N_EMG]) {
        let mut env = [0.0; N_EMG];
        let mut p = [0.0; N_EMG];
        for i in 0..N_EMG {
            let x = if raw[i].is_finite() { raw[i] } else { 0.0 };
            // Band-pass (the high-pass also removes the offset), then full-wave rectify.
            let band = self.low[i].step(self.high[i].step(x));
            env[i] = self.env[i].step(band.abs());
            p[i] = env[i] / self.config.mvc[i];
        }
        (env, p)
    }
}

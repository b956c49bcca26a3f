//! The simulated human operator: a ground-truth stiffness model (T_F, M_sigma, sigma_0, V,
//! MVC), a scripted task of co-contraction and intended force, and the raw EMG at 2 kHz
//! whose envelopes follow the activations (eq. 1-2). Seeded and reproducible.
//!
//! Raw EMG per channel: MVC_i * a_i(t) * n_i(t) * gain + sensor noise + 50 Hz mains hum,
//! with n_i band-limited Gaussian noise (50-250 Hz); `gain` is chosen at construction so
//! that the envelope chain of teleimp_emg reads MVC_i * a_i at steady activation.
//!
//! [`HandForce`]: the operator's bias-free hand force in the scripted task, T_F a(t) plus
//! an F/T sensor's noise, as the wrist sensor reads it.
//!
//! [`CalibrationSession`]: the three sessions of a calibration (`teleimp calibrate
//! --simulate`) as raw EMG plus what the lab measures: a maximum contraction, isometric
//! pushes with a bias-free F/T sensor, and co-contraction trials with measured stiffness.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};
use teleimp_dsp::Biquad;
use teleimp_emg::{
    null_space_projector, Envelope, EnvelopeConfig, EstimatorModel, StiffnessModel, N_EMG,
};

/// A small deterministic generator (xorshift64* + Box-Muller).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn gaussian(&mut self) -> f64 {
        let (u1, u2) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// The operator's true parameters.
#[derive(Debug, Clone)]
pub struct Operator {
    pub model: StiffnessModel,
    pub mvc: [f64; N_EMG],
    /// Channel weights of co-contraction and of force production (activations).
    pub co_weights: [f64; N_EMG],
    pub force_weights: [f64; N_EMG],
}

impl Operator {
    /// A plausible operator drawn from `seed`.
    pub fn new(seed: u64) -> Self {
        let mut r = Rng::new(seed);
        let t_f = SMatrix::<f64, 3, N_EMG>::from_fn(|_, _| r.uniform() * 60.0 - 30.0);
        let model = StiffnessModel {
            q: null_space_projector(&t_f),
            t_f,
            m_sigma: SMatrix::from_fn(|_, _| r.uniform() * 400.0 - 200.0),
            sigma_0: Vector3::new(250.0, 200.0, 350.0),
            v: *Rotation3::from_euler_angles(0.1, -0.2, 0.3).matrix(),
            sigma_min: 50.0,
            k_rot: 20.0,
        };
        Self {
            model,
            mvc: core::array::from_fn(|_| 0.2 + 0.3 * r.uniform()),
            co_weights: core::array::from_fn(|_| 0.3 + 0.4 * r.uniform()),
            force_weights: core::array::from_fn(|_| r.uniform()),
        }
    }

    /// Activations for co-contraction c and force effort f (both 0..1).
    pub fn activations(&self, c: f64, f: f64) -> SVector<f64, N_EMG> {
        SVector::from_fn(|i, _| {
            (0.05 + c * self.co_weights[i] + f * self.force_weights[i] * 0.5).clamp(0.0, 1.0)
        })
    }

    /// The scripted peg-in-hole task at time t (s): (co-contraction, force effort).
    /// 0-2 s reach (relaxed), 2-4 s insert (rising co-contraction), 4-6 s push (force),
    /// 6-8 s pull off (co-contraction falls), then relaxed; the cycle repeats every 10 s.
    pub fn script(t: f64) -> (f64, f64) {
        let t = t.rem_euclid(10.0);
        let smooth = |x: f64| {
            let x = x.clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        };
        let c = 0.1 + 0.6 * (smooth((t - 2.0) / 2.0) - smooth((t - 6.0) / 2.0));
        let f = 0.8 * (smooth(t - 4.0) - smooth(t - 5.5));
        (c, f)
    }
}

/// The true parameters of simulated operator `seed` as an estimator's model at `rate_hz`:
/// what stiffness-estimator and `teleimp estimate` run with when no operator file is given.
pub fn true_estimator_model(seed: u64, rate_hz: f64) -> EstimatorModel {
    let operator = Operator::new(seed);
    EstimatorModel {
        model: operator.model,
        envelope: EnvelopeConfig {
            rate_hz,
            mvc: operator.mvc,
            ..Default::default()
        },
        which: format!("simulated operator {seed}'s true parameters (no --calibration)"),
    }
}

/// Raw EMG at 2 kHz from an operator's activations.
#[derive(Debug, Clone)]
pub struct EmgGenerator {
    rng: Rng,
    shaping: [[Biquad; 2]; N_EMG],
    gain: f64,
    pub sensor_noise: f64,
    pub hum: f64,
    t: f64,
}

impl EmgGenerator {
    pub const RATE_HZ: f64 = 2000.0;

    pub fn new(seed: u64) -> Self {
        let fs = Self::RATE_HZ;
        let shaping = [[
            Biquad::butterworth_highpass(50.0, fs),
            Biquad::butterworth_lowpass(250.0, fs),
        ]; N_EMG];
        let mut g = Self {
            rng: Rng::new(seed ^ 0x5eed),
            shaping,
            gain: 1.0,
            sensor_noise: 0.002,
            hum: 0.003,
            t: 0.0,
        };
        // Calibrate the gain: the envelope of a unit activation through teleimp's chain.
        let mut probe = g.clone();
        probe.sensor_noise = 0.0;
        probe.hum = 0.0;
        let mut env = Envelope::new(EnvelopeConfig::default());
        let (mut sum, mut n) = (0.0, 0);
        for k in 0..40_000 {
            let raw = probe.sample(&SVector::repeat(1.0), &[1.0; N_EMG]);
            let (e, _) = env.step(&raw);
            if k > 4000 {
                sum += e.iter().sum::<f64>() / N_EMG as f64;
                n += 1;
            }
        }
        g.gain = n as f64 / sum;
        g
    }

    /// One 2 kHz sample of all channels for activations `a` and the operator's MVC.
    pub fn sample(&mut self, a: &SVector<f64, N_EMG>, mvc: &[f64; N_EMG]) -> [f64; N_EMG] {
        self.t += 1.0 / Self::RATE_HZ;
        let hum = self.hum * (2.0 * std::f64::consts::PI * 50.0 * self.t).sin();
        core::array::from_fn(|i| {
            let w = self.rng.gaussian();
            let [hp, lp] = &mut self.shaping[i];
            let n = lp.step(hp.step(w));
            mvc[i] * a[i] * n * self.gain + self.sensor_noise * self.rng.gaussian() + hum
        })
    }
}

/// The simulated operator's bias-free hand force as the wrist F/T sensor reads it
/// (ft-acquisition's `sim` source): F = T_F a(t) of eq. 1 for the activations of the
/// scripted task ([`Operator::script`]) plus the sensor noise of a calibration session,
/// [`CalibrationSession::FORCE_NOISE_N`] per force axis; the torques are noise only (a
/// hundredth of it). Driven by the stream time on the graph's epoch, it is in step with
/// the operator's EMG (emg-acquisition, same seed): the force and the EMG of one run belong
/// together, a calibration recording.
#[derive(Debug, Clone)]
pub struct HandForce {
    pub operator: Operator,
    noise: Rng,
}

impl HandForce {
    /// Operator `seed` (the seed of its EMG), with the noise also drawn from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            operator: Operator::new(seed),
            noise: Rng::new(seed ^ 0xf7),
        }
    }

    /// The reading at script time t (s): fx fy fz (N), tx ty tz (N m). The noise is drawn
    /// per call, in order: the same seed and times give the same readings.
    pub fn at(&mut self, t: f64) -> [f64; 6] {
        let (c, f) = Operator::script(t);
        let force = self.operator.model.t_f * self.operator.activations(c, f);
        let n = CalibrationSession::FORCE_NOISE_N;
        core::array::from_fn(|i| match i < 3 {
            true => force[i] + self.noise.gaussian() * n,
            false => self.noise.gaussian() * n * 0.01,
        })
    }
}

/// Which calibration session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionKind {
    /// All channels at maximum voluntary contraction.
    Mvc,
    /// Isometric pushes in +-x, +-y, +-z at several levels.
    Pushes,
    /// Co-contraction trials, each with a measured 3x3 stiffness.
    Stiffness,
}

/// One hold of a session: ramp from rest to `a`, hold, ramp back, rest.
#[derive(Debug, Clone)]
struct Hold {
    a: SVector<f64, N_EMG>,
    hold_s: f64,
    trial: u32,
    stiffness: Matrix3<f64>,
}

/// One 2 kHz sample of a simulated session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSample {
    pub t: f64,
    pub raw: [f64; N_EMG],
    /// The operator's true activations.
    pub activation: SVector<f64, N_EMG>,
    /// Bias-free F/T reading: T_F a plus sensor noise, N.
    pub force: Vector3<f64>,
    /// The hold (1, 2, ...; 0 outside holds): in a stiffness session the trial, whose
    /// measured stiffness is `stiffness` (zero elsewhere).
    pub trial: u32,
    pub stiffness: Matrix3<f64>,
}

/// A scripted calibration session of an operator: the holds are drawn from `seed` at
/// construction, the EMG and sensor noise when it runs (also from `seed`).
///
/// Timeline: [`Self::WARMUP_S`] at rest, then per hold a smooth ramp of [`Self::RAMP_S`]
/// to the hold's activations, the hold, a ramp back and [`Self::REST_S`] at rest.
/// - Mvc: one 3 s hold with every channel at activation 1.
/// - Pushes: +-x, +-y, +-z at 5, 10 and 20 N, 1.5 s each; each push starts from its own
///   random co-contraction pattern (so P P^T spans all channels) plus the least-norm change
///   that makes T_F a the target, clamped to 0..1 (the F/T sensor reads T_F a, whether or
///   not a clamp kept it from the target). CHOICE: one least-norm step, not the closest
///   feasible activations, which pin many channels to the bounds and leave P P^T badly
///   conditioned.
/// - Stiffness: [`Self::STIFFNESS_TRIALS`] trials of 2 s at co-contraction 0.1..0.7, the
///   operator's co-contraction weights each scaled by a random 0.4..1.6 per channel and
///   trial; "measured" stiffness V diag(sigma(a)) V^T plus symmetric noise of
///   [`Self::STIFFNESS_NOISE`] N/m per entry (about 1-2 % of the stiffness).
#[derive(Debug, Clone)]
pub struct CalibrationSession {
    pub kind: SessionKind,
    holds: Vec<Hold>,
    rest: SVector<f64, N_EMG>,
    seed: u64,
}

impl CalibrationSession {
    pub const WARMUP_S: f64 = 1.5;
    pub const RAMP_S: f64 = 0.5;
    pub const REST_S: f64 = 0.5;
    /// Per axis, N (a 6-axis F/T sensor's noise).
    pub const FORCE_NOISE_N: f64 = 0.2;
    /// Per entry of the measured stiffness, N/m.
    pub const STIFFNESS_NOISE: f64 = 5.0;
    /// Push levels, N.
    pub const PUSH_LEVELS: [f64; 3] = [5.0, 10.0, 20.0];
    pub const STIFFNESS_TRIALS: u32 = 16;

    pub fn new(kind: SessionKind, op: &Operator, seed: u64) -> Self {
        let mut r = Rng::new(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ kind as u64);
        let rest = op.activations(0.0, 0.0);
        let hold = |a, hold_s, trial| Hold {
            a,
            hold_s,
            trial,
            stiffness: Matrix3::zeros(),
        };
        let holds = match kind {
            SessionKind::Mvc => vec![hold(SVector::repeat(1.0), 3.0, 1)],
            SessionKind::Pushes => {
                let t_f = op.model.t_f;
                let right_inverse = t_f.transpose()
                    * (t_f * t_f.transpose())
                        .try_inverse()
                        .expect("the simulated T_F has rank 3");
                let mut holds = vec![];
                for axis in 0..3 {
                    for sign in [1.0, -1.0] {
                        for level in Self::PUSH_LEVELS {
                            let mut target = Vector3::zeros();
                            target[axis] = sign * level;
                            let base =
                                SVector::<f64, N_EMG>::from_fn(|_, _| 0.05 + 0.35 * r.uniform());
                            let a = (base + right_inverse * (target - t_f * base))
                                .map(|x| x.clamp(0.0, 1.0));
                            holds.push(hold(a, 1.5, holds.len() as u32 + 1));
                        }
                    }
                }
                holds
            }
            SessionKind::Stiffness => (0..Self::STIFFNESS_TRIALS)
                .map(|j| {
                    let c = 0.1 + 0.6 * j as f64 / (Self::STIFFNESS_TRIALS - 1) as f64;
                    let a = SVector::<f64, N_EMG>::from_fn(|i, _| {
                        (0.05 + c * op.co_weights[i] * (0.4 + 1.2 * r.uniform())).clamp(0.0, 1.0)
                    });
                    let v = op.model.v;
                    let noise = Matrix3::from_fn(|_, _| r.gaussian() * Self::STIFFNESS_NOISE);
                    let stiffness = v * Matrix3::from_diagonal(&op.model.sigma(&a)) * v.transpose()
                        + (noise + noise.transpose()) * std::f64::consts::FRAC_1_SQRT_2;
                    Hold {
                        a,
                        hold_s: 2.0,
                        trial: j + 1,
                        stiffness,
                    }
                })
                .collect(),
        };
        Self {
            kind,
            holds,
            rest,
            seed,
        }
    }

    pub fn duration_s(&self) -> f64 {
        Self::WARMUP_S
            + self
                .holds
                .iter()
                .map(|h| 2.0 * Self::RAMP_S + h.hold_s + Self::REST_S)
                .sum::<f64>()
    }

    /// Number of samples at [`EmgGenerator::RATE_HZ`].
    pub fn len(&self) -> usize {
        let n = |seconds: f64| (seconds * EmgGenerator::RATE_HZ).round() as usize;
        n(Self::WARMUP_S)
            + self
                .holds
                .iter()
                .map(|h| 2 * n(Self::RAMP_S) + n(h.hold_s) + n(Self::REST_S))
                .sum::<usize>()
    }

    pub fn is_empty(&self) -> bool {
        self.holds.is_empty()
    }

    /// Runs the session: `f` gets every sample in order.
    pub fn run(&self, op: &Operator, mut f: impl FnMut(&SessionSample)) {
        let mut gen = EmgGenerator::new(self.seed ^ (0x100 + self.kind as u64));
        let mut r = Rng::new(self.seed ^ (0xf0_7ce + self.kind as u64));
        let smooth = |x: f64| {
            let x = x.clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        };
        // In samples: the start of each hold's ramp, the ramp and the hold.
        let n = |seconds: f64| (seconds * EmgGenerator::RATE_HZ).round() as usize;
        let ramp = n(Self::RAMP_S);
        let mut starts = Vec::with_capacity(self.holds.len());
        let mut k0 = n(Self::WARMUP_S);
        for h in &self.holds {
            starts.push(k0);
            k0 += 2 * ramp + n(h.hold_s) + n(Self::REST_S);
        }
        let mut seg = 0;
        for k in 0..self.len() {
            let t = k as f64 / EmgGenerator::RATE_HZ;
            while seg + 1 < starts.len() && k >= starts[seg + 1] {
                seg += 1;
            }
            let h = &self.holds[seg];
            let hold = n(h.hold_s);
            let (w, in_hold) = match k.checked_sub(starts[seg]) {
                None => (0.0, false),
                Some(j) if j < ramp => (smooth(j as f64 / ramp as f64), false),
                Some(j) if j < ramp + hold => (1.0, true),
                Some(j) => (
                    1.0 - smooth((j + 1 - ramp - hold) as f64 / ramp as f64),
                    false,
                ),
            };
            let a = self.rest + (h.a - self.rest) * w;
            let raw = gen.sample(&a, &op.mvc);
            let noise = Vector3::from_fn(|_, _| r.gaussian() * Self::FORCE_NOISE_N);
            let trial = if in_hold { h.trial } else { 0 };
            f(&SessionSample {
                t,
                raw,
                activation: a,
                force: op.model.force(&a) + noise,
                trial,
                stiffness: if trial > 0 {
                    h.stiffness
                } else {
                    Matrix3::zeros()
                },
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelopes_follow_the_activations_and_runs_are_reproducible() {
        let op = Operator::new(1);
        let mut gen = EmgGenerator::new(1);
        let mut env = Envelope::new(EnvelopeConfig {
            mvc: op.mvc,
            ..Default::default()
        });
        let a = op.activations(0.5, 0.3);
        let mut p = [0.0; N_EMG];
        let mut acc = [0.0; N_EMG];
        for k in 0..20_000 {
            p = env.step(&gen.sample(&a, &op.mvc)).1;
            if k >= 10_000 {
                for i in 0..N_EMG {
                    acc[i] += p[i] / 10_000.0;
                }
            }
        }
        let _ = p;
        for i in 0..N_EMG {
            assert!(
                (acc[i] - a[i]).abs() < 0.05 * a[i] + 0.01,
                "channel {i}: {} vs {}",
                acc[i],
                a[i]
            );
        }
        let mut g1 = EmgGenerator::new(9);
        let mut g2 = EmgGenerator::new(9);
        for _ in 0..100 {
            assert_eq!(g1.sample(&a, &op.mvc), g2.sample(&a, &op.mvc));
        }
    }

    /// The computation ft-acquisition's `sim` source made before [`HandForce`] held it.
    fn hand_force_as_before(operator: &Operator, noise: &mut Rng, t: f64) -> [f64; 6] {
        let (c, f) = Operator::script(t);
        let force = operator.model.t_f * operator.activations(c, f);
        let n = CalibrationSession::FORCE_NOISE_N;
        core::array::from_fn(|i| match i < 3 {
            true => force[i] + noise.gaussian() * n,
            false => noise.gaussian() * n * 0.01,
        })
    }

    #[test]
    fn hand_force_is_the_former_sim_source_sample_for_sample() {
        for seed in [1, 3, 42] {
            let mut hand = HandForce::new(seed);
            let (operator, mut noise) = (Operator::new(seed), Rng::new(seed ^ 0xf7));
            // Two script cycles at 200 Hz from a start on the graph's epoch, then times far
            // into a run (the clock of a process started late begins at a large index).
            let times = (0..4000)
                .chain(1_000_000..1_000_300)
                .map(|k| k as f64 / 200.0);
            for (k, t) in times.enumerate() {
                let (got, want) = (hand.at(t), hand_force_as_before(&operator, &mut noise, t));
                assert_eq!(
                    got.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "seed {seed} #{k}"
                );
            }
        }
    }

    #[test]
    fn hand_force_is_t_f_a_plus_the_session_noise() {
        let mut hand = HandForce::new(3);
        let (mut force_err, mut torque, n) = (0.0, 0.0, 4000);
        for k in 0..n {
            let t = k as f64 / 200.0;
            let (c, f) = Operator::script(t);
            let truth = hand.operator.model.force(&hand.operator.activations(c, f));
            let ft = hand.at(t);
            force_err += (Vector3::new(ft[0], ft[1], ft[2]) - truth).norm_squared();
            torque += Vector3::new(ft[3], ft[4], ft[5]).norm_squared();
        }
        let per_axis = |sum: f64| (sum / (3 * n) as f64).sqrt();
        let noise = CalibrationSession::FORCE_NOISE_N;
        assert!((per_axis(force_err) - noise).abs() < 0.01);
        assert!((per_axis(torque) - 0.01 * noise).abs() < 0.0005);
    }
}

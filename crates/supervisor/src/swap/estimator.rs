//! The stiffness estimator as a [`HotSwapStream`]: K_h estimates on estimator/stiffness
//! (standby: estimator/standby), numbered by the EMG sample they end on
//! ([`teleimp_handover::estimate_seq`]), compared by the relative Frobenius
//! difference of K_h, windows sent as [`EstimatorCommand`]s on estimator/control.

use ipc_types::services::{ESTIMATOR_CONTROL, STIFFNESS, STIFFNESS_STANDBY};
use ipc_types::{EstimatorCommand, StiffnessEstimate};
use teleimp_handover::Window;
use teleimp_runtime::{Context, Publisher};

use super::stream::{HotSwapStream, SwapSample, Taps};
use crate::error::Error;

/// The program whose stream this is (the file name of the graph's `binary`).
pub const PROGRAM: &str = "stiffness-estimator";

pub struct Estimator {
    control: Publisher<EstimatorCommand>,
}

impl Estimator {
    pub fn open(ctx: &Context) -> Result<Self, Error> {
        Ok(Self {
            control: ctx.publisher(&ESTIMATOR_CONTROL)?,
        })
    }
}

impl SwapSample for StiffnessEstimate {
    fn instance(&self) -> u64 {
        self.instance
    }
}

impl HotSwapStream for Estimator {
    type Sample = StiffnessEstimate;
    const SAMPLE: &'static str = "estimate";
    // `--calibration` is the estimator's older name of `--config`.
    const CONFIG_FLAGS: &'static [&'static str] = &["--config", "--calibration"];

    fn subscribe(&self, ctx: &Context) -> Result<Taps<StiffnessEstimate>, Error> {
        Ok(Taps {
            main: ctx.subscriber(&STIFFNESS)?,
            standby: ctx.subscriber(&STIFFNESS_STANDBY)?,
        })
    }

    fn difference(&self, candidate: &StiffnessEstimate, running: &StiffnessEstimate) -> f64 {
        relative_difference(candidate, running)
    }

    fn send_window(&self, instance: u64, w: Window) -> Result<(), Error> {
        self.control.send(EstimatorCommand {
            instance,
            publish_from: w.from,
            publish_until: w.until,
            ..Default::default()
        })?;
        Ok(())
    }
}

/// Relative Frobenius difference of two K_h: ||K_a - K_b||_F / ||K_b||_F.
pub fn relative_difference(a: &StiffnessEstimate, b: &StiffnessEstimate) -> f64 {
    let (mut d, mut n) = (0.0, 0.0);
    for (x, y) in a.k_h.iter().zip(&b.k_h) {
        d += (x - y) * (x - y);
        n += y * y;
    }
    (d / n.max(f64::MIN_POSITIVE)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_difference_of_k_h() {
        let mut a = StiffnessEstimate::default();
        a.k_h[0] = 100.0;
        let mut b = a;
        assert_eq!(relative_difference(&a, &b), 0.0);
        b.k_h[0] = 101.0;
        assert!((relative_difference(&a, &b) - 1.0 / 101.0).abs() < 1e-12);
    }
}

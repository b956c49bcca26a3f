//! The simulated wrist force/torque sensor between the flange and the tool.
//!
//! Its reading is the wrench the environment applies on the tool (the peg's contacts, and
//! any wrench applied in a test or experiment: [`crate::StepReport::f_ext`]), about the
//! flange origin and expressed in the flange frame (the sensor frame), plus a constant
//! bias and white Gaussian noise:
//!
//!   f_s = R^T f_ext + b_f + n_f,   t_s = R^T t_ext + b_t + n_t,
//!
//! with R the flange orientation in the base frame. Sign convention: a peg pushed up by the
//! table (with the flange pointing down) reads a force along -z of the sensor, towards the
//! flange. The weight and inertia of the tool are not in the reading (the dynamics carry
//! them as the flange payload): the sensor reads as one whose tool load is compensated.

use std::net::{IpAddr, Ipv4Addr};

use nalgebra::{Isometry3, Vector6};
use serde::Deserialize;
use teleimp_config::{Invalid, Peer, Range, Validate};
use teleimp_netft::Scale;

use crate::operator::Rng;

/// The sensor's bias and noise, its calibration, and where robot-sim serves it as a Net
/// F/T over RDT (robot-sim's `[netft]` table).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FtSensorConfig {
    /// Loopback address of the RDT server.
    pub address: IpAddr,
    /// Its UDP port; 0: no server.
    pub port: u16,
    /// The one client it serves and obeys (an address alone: any port of it); datagrams
    /// from anyone else are counted and ignored, as a Net F/T configured for one host.
    pub client: Peer,
    /// The sensor's calibration: counts per N and per N·m.
    pub counts_per_force: f64,
    pub counts_per_torque: f64,
    /// Constant offset of the reading, N (fx fy fz) and N·m (tx ty tz).
    pub bias_force: [f64; 3],
    pub bias_torque: [f64; 3],
    /// Standard deviation of the noise of each force axis, N.
    pub noise_force: f64,
    /// Standard deviation of the noise of each torque axis, N·m.
    pub noise_torque: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for FtSensorConfig {
    fn default() -> Self {
        Self {
            address: IpAddr::V4(Ipv4Addr::LOCALHOST),
            port: teleimp_netft::PORT,
            client: Peer::ip(IpAddr::V4(Ipv4Addr::LOCALHOST)),
            counts_per_force: teleimp_netft::DEFAULT_COUNTS_PER_UNIT,
            counts_per_torque: teleimp_netft::DEFAULT_COUNTS_PER_UNIT,
            bias_force: [2.0, -1.5, 3.0],
            bias_torque: [0.05, -0.04, 0.03],
            noise_force: 0.05,
            noise_torque: 0.002,
            seed: 1,
        }
    }
}

impl Validate for FtSensorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if !self.address.is_loopback() {
            return Err(Invalid::new(
                "address",
                "must be a loopback address (127.0.0.1 or ::1)",
            ));
        }
        let per_unit = Range::closed(1.0, Scale::MAX_COUNTS_PER_UNIT, "counts");
        per_unit.check("counts_per_force", self.counts_per_force)?;
        per_unit.check("counts_per_torque", self.counts_per_torque)?;
        Range::closed(-1000.0, 1000.0, "N").check_each("bias_force", &self.bias_force)?;
        Range::closed(-100.0, 100.0, "Nm").check_each("bias_torque", &self.bias_torque)?;
        Range::closed(0.0, 10.0, "N").check("noise_force", self.noise_force)?;
        Range::closed(0.0, 1.0, "Nm").check("noise_torque", self.noise_torque)
    }
}

impl FtSensorConfig {
    /// The constant offset of each axis: force, then torque.
    pub fn bias(&self) -> [f64; 6] {
        let (f, t) = (self.bias_force, self.bias_torque);
        [f[0], f[1], f[2], t[0], t[1], t[2]]
    }

    /// The counts per unit of its records.
    pub fn scale(&self) -> Result<Scale, &'static str> {
        Scale::new(self.counts_per_force, self.counts_per_torque)
    }
}

/// The sensor: a deterministic function of its seed and the wrenches it is shown.
#[derive(Debug, Clone)]
pub struct FtSensor {
    pub config: FtSensorConfig,
    rng: Rng,
}

impl FtSensor {
    pub fn new(config: FtSensorConfig) -> Self {
        Self {
            rng: Rng::new(config.seed),
            config,
        }
    }

    /// The noise-free, unbiased reading: `f_ext` (base frame, about the flange origin) in
    /// the frame of `flange`.
    pub fn ideal(flange: &Isometry3<f64>, f_ext: &Vector6<f64>) -> [f64; 6] {
        let r_t = flange.rotation.inverse();
        let f = r_t * f_ext.fixed_rows::<3>(0).into_owned();
        let t = r_t * f_ext.fixed_rows::<3>(3).into_owned();
        [f.x, f.y, f.z, t.x, t.y, t.z]
    }

    /// One sample: the ideal reading plus bias and noise.
    pub fn read(&mut self, flange: &Isometry3<f64>, f_ext: &Vector6<f64>) -> [f64; 6] {
        let ideal = Self::ideal(flange, f_ext);
        let c = &self.config;
        let bias = c.bias();
        core::array::from_fn(|i| {
            let sigma = if i < 3 { c.noise_force } else { c.noise_torque };
            ideal[i] + bias[i] + sigma * self.rng.gaussian()
        })
    }
}

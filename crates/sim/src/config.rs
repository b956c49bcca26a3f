//! robot-sim's configuration (configs/robot-sim/default.toml): the simulated controller,
//! its robot and its wrist sensor, validated with its built-in defaults alike.

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::Deserialize;
use teleimp_config::{Invalid, Range, Validate};
use teleimp_fri::robot::QualityThresholds;
use teleimp_robot_model::PayloadConfig;

use crate::ft_sensor::FtSensorConfig;
use crate::kuka::{DrivesConfig, KrlDefaults, Kuka};
use crate::{PegInHole, RobotSim, Scenario, SimConfig};

/// The simulated KUKA LWR 4+ controller speaking FRI, and its wrist F/T sensor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSimConfig {
    /// Where measurements go (the FRI remote).
    pub remote: SocketAddr,
    /// Local address to send from.
    pub bind: SocketAddr,
    /// Measurement period, s (FRI's desiredMsrSampleTime).
    pub period_s: f64,
    /// Initial joint positions, rad.
    pub initial_q: [f64; 7],
    /// Scenario file (relative to the working directory); the built-in peg-in-hole
    /// scenario ([`crate::PEG_IN_HOLE_TOML`]) when absent.
    pub scenario: Option<PathBuf>,
    /// RK4 substeps per cycle.
    pub substeps: u32,
    /// What is on the flange.
    pub payload: PayloadConfig,
    /// FRI quality from the misses, and when command mode starts and ends.
    pub quality: QualityThresholds,
    /// The gains the simulated KRL program holds the robot with in monitor mode.
    pub krl: KrlDefaults,
    /// The simulated wrist F/T sensor and its Net F/T RDT server.
    pub netft: FtSensorConfig,
    /// Phases with the drives off (none by default).
    pub drives: DrivesConfig,
}

impl Default for RobotSimConfig {
    fn default() -> Self {
        Self {
            remote: teleimp_fri::DEFAULT_REMOTE,
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            period_s: 0.001,
            // Flange pointing down, the peg's tip 5 cm above the hole, the elbow swung out:
            // posture A of `teleimp experiment` (its --swivel 2.6).
            initial_q: [0.7734, -1.1717, -1.6937, 1.4496, 1.1844, -1.7306, -0.7324],
            scenario: None,
            substeps: SimConfig::default().substeps,
            payload: PayloadConfig::default(),
            quality: QualityThresholds::default(),
            krl: KrlDefaults::default(),
            netft: FtSensorConfig::default(),
            drives: DrivesConfig::default(),
        }
    }
}

impl Validate for RobotSimConfig {
    fn validate(&self) -> Result<(), Invalid> {
        Range::closed(0.0005, 0.1, "s").check("period_s", self.period_s)?;
        let limits = teleimp_fri::limits::within_position;
        if let Some(i) = (0..7).find(|&i| !limits(i, self.initial_q[i])) {
            return Err(Invalid::new(
                format!("initial_q[{i}]"),
                "outside the joint's position limits",
            ));
        }
        self.quality.validate().map_err(|e| e.within("quality"))?;
        Range::closed(1.0, 64.0, "").check("substeps", f64::from(self.substeps))?;
        self.payload
            .payload()
            .map_err(|e| Invalid::new("payload", e.to_string()))?;
        self.krl.validate().map_err(|e| e.within("krl"))?;
        self.netft.validate().map_err(|e| e.within("netft"))?;
        self.drives.validate().map_err(|e| e.within("drives"))
    }
}

impl RobotSimConfig {
    /// The measurement period, ns.
    pub fn period_ns(&self) -> u64 {
        (self.period_s * 1e9).round() as u64
    }

    /// The controller around the robot at its initial posture in `scenario`; Err if the
    /// payload is not one (see [`Validate`]).
    pub fn kuka(
        &self,
        scenario: Scenario,
    ) -> Result<Kuka<PegInHole>, teleimp_robot_model::PayloadError> {
        let model = teleimp_robot_model::lwr4plus_with(self.payload.payload()?);
        let sim = RobotSim::new(
            model,
            SimConfig {
                substeps: self.substeps,
                ..Default::default()
            },
            self.initial_q.into(),
        );
        let mut kuka = Kuka::new(
            sim,
            PegInHole::new(scenario),
            self.quality.clone(),
            self.krl,
            self.period_s,
        );
        kuka.set_drives(self.drives.clone());
        Ok(kuka)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use teleimp_config::load_validated;

    const DEFAULT_FILE: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/robot-sim/default.toml"
    );

    #[test]
    fn shipped_default_file_equals_built_in_defaults() {
        let c = load_validated::<RobotSimConfig>(Some(Path::new(DEFAULT_FILE)), "robot-sim");
        assert_eq!(c.unwrap(), RobotSimConfig::default());
        RobotSimConfig::default().validate().unwrap();
    }

    #[test]
    fn bad_values_name_the_key() {
        let dir = std::env::temp_dir().join(format!("robot-sim-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cases = [
            ("period_s = 0.0\n", "period_s"),
            (
                "initial_q = [0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
                "initial_q[1]",
            ),
            (
                "[quality]\nmin_command_quality = \"great\"\n",
                "quality.min_command_quality",
            ),
            ("[quality]\nwindow = 0\n", "quality"),
            ("perod_s = 0.001\n", "perod_s"),
            ("substeps = 0\n", "substeps"),
            ("[payload]\nmass = 20.0\n", "payload"),
            (
                "[krl]\njoint_stiffness = [1e4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
                "krl.joint_stiffness",
            ),
            (
                "[krl]\ncart_damping = [0.5, 2.0, 0.0, 0.0, 0.0, 0.0]\n",
                "krl.cart_damping[1]",
            ),
            (
                "[krl]\ncart_stiffness = [1e4, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
                "krl.cart_stiffness[0]",
            ),
            ("[netft]\naddress = \"192.168.1.2\"\n", "netft.address"),
            ("[netft]\naddress = \"0.0.0.0\"\n", "netft.address"),
            (
                "[netft]\ncounts_per_force = 0.0\n",
                "netft.counts_per_force",
            ),
            ("[netft]\nnoise_force = -1.0\n", "netft.noise_force"),
            (
                "[netft]\nbias_torque = [0.0, 1e9, 0.0]\n",
                "netft.bias_torque[1]",
            ),
            ("[netft]\nport = 70000\n", "netft.port"),
            (
                "[[drives.off]]\nat_s = -1.0\nfor_s = 0.5\n",
                "drives.off[0].at_s",
            ),
        ];
        for (i, (text, key)) in cases.iter().enumerate() {
            let path = dir.join(format!("{i}.toml"));
            std::fs::write(&path, text).unwrap();
            let e = load_validated::<RobotSimConfig>(Some(&path), "robot-sim").unwrap_err();
            assert_eq!(e.key, *key, "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_controller_is_built_from_the_configuration() {
        let c = RobotSimConfig::default();
        let scenario = teleimp_config::parse(crate::PEG_IN_HOLE_TOML, Path::new("s")).unwrap();
        let k = c.kuka(scenario).unwrap();
        assert_eq!(k.sim.q.as_slice(), c.initial_q.as_slice());
        assert_eq!(k.krl, c.krl);
        assert_eq!(c.period_ns(), 1_000_000);
    }
}

//! emg-acquisition's `lsl` source: an EMG amplifier's Lab Streaming Layer outlet (Delsys,
//! BrainProducts, g.tec, OpenBCI and others publish one), through liblsl loaded at run time
//! (teleimp_lsl).
//!
//! The stream is resolved by name or type, and refused unless it has the channels asked
//! for and a nominal rate of 2 kHz (sensors/emg's: samples are passed on, never
//! resampled). Each wake-up blocks in liblsl for the next sample, then takes the ones
//! already waiting; every sample is published once, in order, with the amplifier's values
//! as they came (the unit is the outlet's: the operator calibration must use the same).
//! origin_ns is the sample's LSL timestamp plus the inlet's time correction (refreshed
//! every second), i.e. the moment the amplifier took it on this host's CLOCK_MONOTONIC.
//! Samples whose timestamp is not after the previous one are dropped (reordered); a jump of
//! more than 1.5 periods counts the missing samples as gaps; a chunk whose newest sample is
//! more than 50 ms old when it arrives is late; samples with a non-finite value are
//! refused (bad).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Args as ClapArgs;
use ipc_types::{monotonic_ns, EmgSample, N_EMG};
use teleimp_lsl::{format_name, Inlet, Lsl};

use teleimp_nodes::acquisition::{DevicePaced, SourceStats};
use teleimp_runtime::config::Range;

/// The rate sensors/emg carries.
const RATE_HZ: f64 = 2000.0;
const LATE_NS: u64 = 50_000_000;
/// Samples pulled per chunk (0.25 s at 2 kHz).
const CHUNK: usize = 512;

/// The flags of source `lsl`.
#[derive(ClapArgs, Debug)]
pub struct LslArgs {
    /// lsl: the stream's name (as the amplifier's software publishes it); default: the one
    /// stream of --type.
    #[arg(long)]
    pub stream: Option<String>,
    /// lsl: the stream type to look for when no --stream is given.
    #[arg(long = "type", default_value = "EMG")]
    pub kind: String,
    /// lsl: which of the stream's channels are emg1..emg8, 1-based (default: a stream of
    /// exactly 8 channels, in order).
    #[arg(long, value_delimiter = ',')]
    pub channels: Vec<usize>,
    /// lsl: liblsl to load: a path, or a name the dynamic loader finds (pylsl's wheel has
    /// one in site-packages/pylsl/lib/).
    #[arg(long, env = "TELEIMP_LIBLSL", default_value = "liblsl.so.2")]
    pub liblsl: PathBuf,
    /// lsl: an lsl_api.cfg for this process (e.g. KnownPeers, ResolveScope, SessionID);
    /// without it liblsl reads $LSLAPICFG, ./lsl_api.cfg, ~/lsl_api/lsl_api.cfg.
    #[arg(long)]
    pub lsl_config: Option<PathBuf>,
    /// lsl: how long to look for the stream, s.
    #[arg(long, default_value_t = 5.0)]
    pub resolve_timeout: f64,
}

impl teleimp_nodes::acquisition::Device for LslArgs {
    const NAME: &'static str = "lsl";
    const HELP: &'static str = "An amplifier's Lab Streaming Layer outlet";
}

/// The inlet and what it counted.
pub struct LslSource {
    lsl: Arc<Lsl>,
    inlet: Inlet,
    /// Stream channel (0-based) of each of emg1..emg8.
    map: [usize; N_EMG],
    correction_s: f64,
    last_correction_ns: u64,
    last_ts: Option<f64>,
    sample: Vec<f64>,
    data: Vec<f64>,
    stamps: Vec<f64>,
    stats: SourceStats,
    reported: [bool; 3],
    pub describe: String,
}

type Error = Box<dyn std::error::Error>;

impl LslSource {
    /// Loads liblsl, finds the stream, checks it and opens an inlet: every refusal here
    /// comes before the process joins the graph.
    pub fn open(args: &LslArgs) -> Result<Self, Error> {
        Range::above(0.0, 600.0, "s").flag("resolve-timeout", args.resolve_timeout)?;
        if !args.channels.is_empty() && args.channels.len() != N_EMG {
            return Err(format!(
                "--channels: {} given, sensors/emg has {N_EMG}",
                args.channels.len()
            )
            .into());
        }
        if let Some(&c) = args.channels.iter().find(|&&c| c == 0) {
            return Err(format!("--channels: {c}: channels are numbered from 1").into());
        }
        let lsl = Lsl::load(&args.liblsl, args.lsl_config.as_deref())?;
        let (prop, value) = match &args.stream {
            Some(name) => ("name", name.as_str()),
            None => ("type", args.kind.as_str()),
        };
        let found = lsl.resolve(prop, value, args.resolve_timeout)?;
        let info = match found.len() {
            0 => {
                return Err(format!(
                    "no LSL stream of {prop} '{value}' found within {} s (liblsl {}; is the \
                     outlet running, and in the same SessionID and KnownPeers?)",
                    args.resolve_timeout,
                    lsl.library_version()
                )
                .into())
            }
            1 => &found[0],
            _ => {
                let names: Vec<String> = found
                    .iter()
                    .map(|i| format!("'{}' ({})", i.name(), i.source_id()))
                    .collect();
                return Err(format!(
                    "{} LSL streams of {prop} '{value}': {}; choose one with --stream NAME",
                    found.len(),
                    names.join(", ")
                )
                .into());
            }
        };
        let (name, channels, rate) = (info.name(), info.channel_count(), info.nominal_srate());
        let format = info.channel_format();
        if format == 3 || format == 0 {
            return Err(format!(
                "LSL stream '{name}' has {} channels, not numbers",
                format_name(format)
            )
            .into());
        }
        let map: [usize; N_EMG] = if args.channels.is_empty() {
            if channels != N_EMG {
                return Err(format!(
                    "LSL stream '{name}' has {channels} channels, sensors/emg takes {N_EMG}: \
                     pick them with --channels"
                )
                .into());
            }
            std::array::from_fn(|i| i)
        } else {
            if let Some(&c) = args.channels.iter().find(|&&c| c > channels) {
                return Err(format!(
                    "--channels: {c}: LSL stream '{name}' has {channels} channels"
                )
                .into());
            }
            std::array::from_fn(|i| args.channels[i] - 1)
        };
        if (rate - RATE_HZ).abs() > 1e-6 {
            return Err(format!(
                "LSL stream '{name}' is at {rate} Hz nominal, sensors/emg at {RATE_HZ} Hz (its \
                 samples are passed on, not resampled: set the amplifier to {RATE_HZ} Hz)"
            )
            .into());
        }
        let mut inlet = info.open(10, args.resolve_timeout)?;
        let correction_s = inlet.time_correction(2.0)?;
        let describe = format!(
            "LSL stream '{name}' ({}, {channels} channels {}, {rate} Hz) via liblsl {} at {}, \
             time correction {:.1} us",
            info.source_id(),
            format_name(format),
            lsl.library_version(),
            lsl.path().display(),
            correction_s * 1e6
        );
        Ok(Self {
            lsl,
            map,
            correction_s,
            last_correction_ns: monotonic_ns(),
            last_ts: None,
            sample: vec![0.0; channels],
            data: vec![0.0; channels * CHUNK],
            stamps: vec![0.0; CHUNK],
            stats: SourceStats::default(),
            reported: [false; 3],
            describe,
            inlet,
        })
    }

    fn say(&mut self, kind: usize, text: impl FnOnce() -> String) {
        if !std::mem::replace(&mut self.reported[kind], true) {
            eprintln!(
                "emg-acquisition: {} (further ones are counted, not shown)",
                text()
            );
        }
    }

    /// Waits at most `max` for the next sample, then takes the ones already waiting.
    fn receive_samples(
        &mut self,
        max: Duration,
        out: &mut Vec<(EmgSample, Option<u64>)>,
    ) -> Result<(), Error> {
        let now = monotonic_ns();
        if now - self.last_correction_ns > 1_000_000_000 {
            // At hand after the first (liblsl refreshes it in the background).
            if let Ok(c) = self.inlet.time_correction(0.0) {
                self.correction_s = c;
            }
            self.last_correction_ns = now;
        }
        let mut sample = std::mem::take(&mut self.sample);
        let first = self.inlet.pull_sample(&mut sample, max.as_secs_f64());
        let first = match first {
            Ok(f) => f,
            Err(e) => {
                self.sample = sample;
                return Err(e.into());
            }
        };
        let Some(ts) = first else {
            self.sample = sample;
            return Ok(());
        };
        self.take(&sample, ts, out);
        self.sample = sample;
        let (mut data, mut stamps) = (
            std::mem::take(&mut self.data),
            std::mem::take(&mut self.stamps),
        );
        let mut newest = ts;
        loop {
            let n = self.inlet.pull_chunk(&mut data, &mut stamps)?;
            let c = self.inlet.channels();
            for k in 0..n {
                self.take(&data[k * c..(k + 1) * c], stamps[k], out);
                newest = newest.max(stamps[k]);
            }
            if n < stamps.len() {
                break;
            }
        }
        (self.data, self.stamps) = (data, stamps);
        self.stats.records += 1;
        let newest_ns = ((newest + self.correction_s) * 1e9).max(0.0) as u64;
        if monotonic_ns().saturating_sub(newest_ns) > LATE_NS {
            self.stats.late_chunks += 1;
        }
        Ok(())
    }

    fn take(&mut self, values: &[f64], ts: f64, out: &mut Vec<(EmgSample, Option<u64>)>) {
        if let Some(last) = self.last_ts {
            if ts <= last {
                self.stats.reordered += 1;
                return self.say(0, || {
                    format!("dropped a sample stamped {ts} s, not after {last} s")
                });
            }
            let missing = ((ts - last) * RATE_HZ).round() as i64 - 1;
            if missing > 0 && (ts - last) * RATE_HZ > 1.5 {
                self.stats.gaps += missing as u64;
            }
        }
        self.last_ts = Some(ts);
        let raw: [f64; N_EMG] = std::array::from_fn(|i| values[self.map[i]]);
        if !raw.iter().all(|v| v.is_finite()) {
            self.stats.bad += 1;
            return self.say(1, || {
                format!("refused a sample with a non-finite value: {raw:?}")
            });
        }
        let origin = ((ts + self.correction_s) * 1e9).max(0.0) as u64;
        let sample = EmgSample {
            raw,
            ..Default::default()
        };
        out.push((sample, Some(origin.min(monotonic_ns()))));
    }

    /// The LSL clock is this host's CLOCK_MONOTONIC; a check at start that it is.
    pub fn clock_matches(&self) -> bool {
        let lsl_ns = (self.lsl.local_clock() * 1e9) as i64;
        (lsl_ns - monotonic_ns() as i64).abs() < 10_000_000
    }
}

impl DevicePaced for LslSource {
    type Sample = EmgSample;

    fn receive(
        &mut self,
        max: Duration,
        out: &mut Vec<(EmgSample, Option<u64>)>,
    ) -> Result<(), Error> {
        self.receive_samples(max, out)
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}

//! Lab Streaming Layer (LSL) inlets through liblsl's C API, loaded at run time.
//!
//! What this crate is for: resolving a stream on the lab network by a property (name or
//! type), reading its description (channel count and format, nominal rate, source id),
//! and pulling its samples with their timestamps and the inlet's time correction, the
//! calls an acquisition process needs. liblsl is opened with `dlopen` when [`Lsl::load`]
//! is called, from the file given (for instance the one inside pylsl's wheel, or an
//! amplifier vendor's), so nothing about LSL is needed to build or to run the rest of
//! the project.
//!
//! What it is not for: outlets, XML metadata, string channels, and any interpretation of
//! the samples (emg-acquisition's). It is not a general LSL binding.
//!
//! The C API (liblsl's `lsl_c.h`, stable since 1.13; the optional calls are checked at
//! load): timestamps are seconds of the sending host's `lsl_local_clock()`, which is
//! `std::chrono::steady_clock`, i.e. CLOCK_MONOTONIC on Linux; `lsl_time_correction` is
//! the offset to add to them for this host's clock. Chunks are multiplexed, channel by
//! channel within a sample; their sizes count values, not samples.

use std::ffi::{c_char, c_double, c_ulong, c_void, CStr, CString};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What went wrong, said so that the user can act on it.
#[derive(Debug)]
pub enum LslError {
    /// liblsl could not be opened, or lacks a function this crate calls.
    Load { path: PathBuf, reason: String },
    /// An LSL call failed (its error code and liblsl's last error, where it has one).
    Call {
        call: &'static str,
        code: i32,
        detail: String,
    },
    /// A string argument with a NUL byte.
    Argument(String),
}

impl fmt::Display for LslError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Load { path, reason } => {
                write!(f, "cannot load liblsl from {}: {reason}", path.display())
            }
            Self::Call { call, code, detail } => {
                let what = match *code {
                    -1 => "timed out",
                    -2 => "the stream was lost",
                    -3 => "bad argument",
                    -4 => "internal error",
                    _ => "failed",
                };
                write!(
                    f,
                    "{call}: {what} (code {code}){}",
                    if detail.is_empty() {
                        String::new()
                    } else {
                        format!(": {detail}")
                    }
                )
            }
            Self::Argument(a) => write!(f, "'{a}' contains a NUL byte"),
        }
    }
}

impl std::error::Error for LslError {}

type Result<T> = std::result::Result<T, LslError>;

type Handle = *mut c_void;

/// The functions of liblsl this crate calls, resolved once.
struct Api {
    library_version: unsafe extern "C" fn() -> i32,
    local_clock: unsafe extern "C" fn() -> c_double,
    resolve_byprop:
        unsafe extern "C" fn(*mut Handle, u32, *const c_char, *const c_char, i32, c_double) -> i32,
    get_channel_count: unsafe extern "C" fn(Handle) -> i32,
    get_nominal_srate: unsafe extern "C" fn(Handle) -> c_double,
    get_channel_format: unsafe extern "C" fn(Handle) -> i32,
    get_name: unsafe extern "C" fn(Handle) -> *const c_char,
    get_type: unsafe extern "C" fn(Handle) -> *const c_char,
    get_source_id: unsafe extern "C" fn(Handle) -> *const c_char,
    destroy_streaminfo: unsafe extern "C" fn(Handle),
    create_inlet: unsafe extern "C" fn(Handle, i32, i32, i32) -> Handle,
    destroy_inlet: unsafe extern "C" fn(Handle),
    open_stream: unsafe extern "C" fn(Handle, c_double, *mut i32),
    time_correction: unsafe extern "C" fn(Handle, c_double, *mut i32) -> c_double,
    pull_sample_d: unsafe extern "C" fn(Handle, *mut c_double, i32, c_double, *mut i32) -> c_double,
    pull_chunk_d: unsafe extern "C" fn(
        Handle,
        *mut c_double,
        *mut c_double,
        c_ulong,
        c_ulong,
        c_double,
        *mut i32,
    ) -> c_ulong,
    last_error: Option<unsafe extern "C" fn() -> *const c_char>,
}

/// An opened liblsl.
pub struct Lsl {
    api: Api,
    path: PathBuf,
    // Keeps the library mapped while `api`'s pointers are in use; dropped last.
    _library: libloading::Library,
}

/// The channel formats of the C API (`lsl_channel_format_t`).
pub fn format_name(format: i32) -> &'static str {
    match format {
        1 => "float32",
        2 => "double64",
        3 => "string",
        4 => "int32",
        5 => "int16",
        6 => "int8",
        7 => "int64",
        _ => "undefined",
    }
}

impl Lsl {
    /// Opens liblsl at `path` (a file, or a name the dynamic loader searches, e.g.
    /// `liblsl.so.2`). `config`: an lsl_api.cfg that takes precedence over every other
    /// (it is given to liblsl before any other call, as liblsl requires).
    pub fn load(path: &Path, config: Option<&Path>) -> Result<Arc<Self>> {
        let load = |reason: String| LslError::Load {
            path: path.to_path_buf(),
            reason,
        };
        // SAFETY: loading liblsl runs its static initialisers, which only set up its own
        // state; the path is the user's choice of liblsl.
        let library = unsafe { libloading::Library::new(path) }.map_err(|e| load(e.to_string()))?;
        macro_rules! get {
            ($name:literal) => {
                // SAFETY: the symbol is liblsl's C function of that name; its type is the
                // one lsl_c.h declares (checked against the header by hand, once).
                *unsafe { library.get(concat!($name, "\0").as_bytes()) }.map_err(|e| {
                    load(format!(
                        "no {} ({e}): not liblsl, or older than 1.13",
                        $name
                    ))
                })?
            };
        }
        // SAFETY: as above; an optional function.
        let last_error = unsafe { library.get(b"lsl_last_error\0") }.ok().map(|s| *s);
        let api = Api {
            library_version: get!("lsl_library_version"),
            local_clock: get!("lsl_local_clock"),
            resolve_byprop: get!("lsl_resolve_byprop"),
            get_channel_count: get!("lsl_get_channel_count"),
            get_nominal_srate: get!("lsl_get_nominal_srate"),
            get_channel_format: get!("lsl_get_channel_format"),
            get_name: get!("lsl_get_name"),
            get_type: get!("lsl_get_type"),
            get_source_id: get!("lsl_get_source_id"),
            destroy_streaminfo: get!("lsl_destroy_streaminfo"),
            create_inlet: get!("lsl_create_inlet"),
            destroy_inlet: get!("lsl_destroy_inlet"),
            open_stream: get!("lsl_open_stream"),
            time_correction: get!("lsl_time_correction"),
            pull_sample_d: get!("lsl_pull_sample_d"),
            pull_chunk_d: get!("lsl_pull_chunk_d"),
            last_error,
        };
        if let Some(config) = config {
            let text = std::fs::read_to_string(config)
                .map_err(|e| load(format!("--lsl-config {}: {e}", config.display())))?;
            // SAFETY: as above.
            let set: unsafe extern "C" fn(*const c_char) = *unsafe { library.get(b"lsl_set_config_content\0") }
                .map_err(|_| load("no lsl_set_config_content: liblsl older than 1.14 cannot take a config file here (set LSLAPICFG instead)".into()))?;
            let text =
                CString::new(text).map_err(|_| LslError::Argument(config.display().to_string()))?;
            // SAFETY: called before any other LSL call (only symbol lookups so far), with a
            // NUL-terminated string that lives across the call.
            unsafe { set(text.as_ptr()) };
        }
        Ok(Arc::new(Self {
            api,
            path: path.to_path_buf(),
            _library: library,
        }))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// liblsl's version, e.g. 118 for 1.18.
    pub fn library_version(&self) -> i32 {
        // SAFETY: no arguments.
        unsafe { (self.api.library_version)() }
    }

    /// The LSL clock of this host, s (CLOCK_MONOTONIC on Linux).
    pub fn local_clock(&self) -> f64 {
        // SAFETY: no arguments.
        unsafe { (self.api.local_clock)() }
    }

    fn detail(&self) -> String {
        match self.api.last_error {
            // SAFETY: liblsl returns a pointer to its own NUL-terminated buffer.
            Some(f) => unsafe {
                let p = f();
                if p.is_null() {
                    String::new()
                } else {
                    CStr::from_ptr(p).to_string_lossy().into_owned()
                }
            },
            None => String::new(),
        }
    }

    fn check(&self, call: &'static str, code: i32) -> Result<()> {
        if code == 0 {
            Ok(())
        } else {
            Err(LslError::Call {
                call,
                code,
                detail: self.detail(),
            })
        }
    }

    /// The streams whose `prop` ("name", "type", "source_id") is `value`, waiting up to
    /// `timeout` s for at least one (at most 16 returned).
    pub fn resolve(
        self: &Arc<Self>,
        prop: &str,
        value: &str,
        timeout: f64,
    ) -> Result<Vec<StreamInfo>> {
        let p = CString::new(prop).map_err(|_| LslError::Argument(prop.into()))?;
        let v = CString::new(value).map_err(|_| LslError::Argument(value.into()))?;
        let mut found = [std::ptr::null_mut(); 16];
        // SAFETY: the buffer has 16 slots, as passed; the strings outlive the call.
        let n = unsafe {
            (self.api.resolve_byprop)(found.as_mut_ptr(), 16, p.as_ptr(), v.as_ptr(), 1, timeout)
        };
        if n < 0 {
            return Err(LslError::Call {
                call: "lsl_resolve_byprop",
                code: n,
                detail: self.detail(),
            });
        }
        Ok(found[..n as usize]
            .iter()
            .map(|&raw| StreamInfo {
                lsl: self.clone(),
                raw,
            })
            .collect())
    }
}

/// A stream's description; destroyed when dropped.
pub struct StreamInfo {
    lsl: Arc<Lsl>,
    raw: Handle,
}

impl StreamInfo {
    fn text(&self, f: unsafe extern "C" fn(Handle) -> *const c_char) -> String {
        // SAFETY: a live streaminfo; liblsl returns a NUL-terminated string it owns.
        unsafe {
            let p = f(self.raw);
            if p.is_null() {
                String::new()
            } else {
                CStr::from_ptr(p).to_string_lossy().into_owned()
            }
        }
    }
    pub fn name(&self) -> String {
        self.text(self.lsl.api.get_name)
    }
    pub fn kind(&self) -> String {
        self.text(self.lsl.api.get_type)
    }
    pub fn source_id(&self) -> String {
        self.text(self.lsl.api.get_source_id)
    }
    pub fn channel_count(&self) -> usize {
        // SAFETY: a live streaminfo.
        unsafe { (self.lsl.api.get_channel_count)(self.raw) }.max(0) as usize
    }
    /// Nominal sampling rate, Hz (0: irregular).
    pub fn nominal_srate(&self) -> f64 {
        // SAFETY: a live streaminfo.
        unsafe { (self.lsl.api.get_nominal_srate)(self.raw) }
    }
    /// `lsl_channel_format_t` (see [`format_name`]).
    pub fn channel_format(&self) -> i32 {
        // SAFETY: a live streaminfo.
        unsafe { (self.lsl.api.get_channel_format)(self.raw) }
    }

    /// An inlet on this stream, buffering up to `max_buffer_s` seconds, recovering from a
    /// restarted outlet; the stream is opened (waiting up to `timeout` s).
    pub fn open(&self, max_buffer_s: i32, timeout: f64) -> Result<Inlet> {
        let api = &self.lsl.api;
        // SAFETY: a live streaminfo; liblsl copies it into the inlet.
        let raw = unsafe { (api.create_inlet)(self.raw, max_buffer_s, 0, 1) };
        if raw.is_null() {
            return Err(LslError::Call {
                call: "lsl_create_inlet",
                code: -4,
                detail: self.lsl.detail(),
            });
        }
        let inlet = Inlet {
            lsl: self.lsl.clone(),
            raw,
            channels: self.channel_count(),
        };
        let mut ec = 0;
        // SAFETY: a live inlet and an error code we own.
        unsafe { (api.open_stream)(raw, timeout, &mut ec) };
        self.lsl.check("lsl_open_stream", ec)?;
        Ok(inlet)
    }
}

impl Drop for StreamInfo {
    fn drop(&mut self) {
        // SAFETY: ours to destroy, once.
        unsafe { (self.lsl.api.destroy_streaminfo)(self.raw) };
    }
}

/// A stream inlet; closed when dropped.
pub struct Inlet {
    lsl: Arc<Lsl>,
    raw: Handle,
    channels: usize,
}

impl Inlet {
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Waits up to `timeout` s for one sample; its timestamp (sender's clock, s), or None
    /// if none came. `sample` holds at least [`Inlet::channels`] values.
    pub fn pull_sample(&mut self, sample: &mut [f64], timeout: f64) -> Result<Option<f64>> {
        assert!(sample.len() >= self.channels);
        let mut ec = 0;
        // SAFETY: a live inlet; the buffer holds `channels` values, as passed.
        let ts = unsafe {
            (self.lsl.api.pull_sample_d)(
                self.raw,
                sample.as_mut_ptr(),
                self.channels as i32,
                timeout,
                &mut ec,
            )
        };
        if ec == -1 {
            return Ok(None);
        }
        self.lsl.check("lsl_pull_sample_d", ec)?;
        Ok((ts != 0.0).then_some(ts))
    }

    /// The samples already waiting, without blocking: how many were written to `data`
    /// (multiplexed) and `stamps`, at most `stamps.len()`.
    pub fn pull_chunk(&mut self, data: &mut [f64], stamps: &mut [f64]) -> Result<usize> {
        let samples = stamps.len().min(data.len() / self.channels.max(1));
        let mut ec = 0;
        // SAFETY: a live inlet; both buffers hold what is passed.
        let values = unsafe {
            (self.lsl.api.pull_chunk_d)(
                self.raw,
                data.as_mut_ptr(),
                stamps.as_mut_ptr(),
                (samples * self.channels) as c_ulong,
                samples as c_ulong,
                0.0,
                &mut ec,
            )
        };
        if ec != -1 {
            self.lsl.check("lsl_pull_chunk_d", ec)?;
        }
        Ok(values as usize / self.channels.max(1))
    }

    /// The offset to add to this stream's timestamps for this host's LSL clock, s
    /// (waiting up to `timeout` s for the first estimate; later ones are at hand).
    pub fn time_correction(&mut self, timeout: f64) -> Result<f64> {
        let mut ec = 0;
        // SAFETY: a live inlet and an error code we own.
        let tc = unsafe { (self.lsl.api.time_correction)(self.raw, timeout, &mut ec) };
        self.lsl.check("lsl_time_correction", ec)?;
        Ok(tc)
    }
}

impl Drop for Inlet {
    fn drop(&mut self) {
        // SAFETY: ours to destroy, once.
        unsafe { (self.lsl.api.destroy_inlet)(self.raw) };
    }
}

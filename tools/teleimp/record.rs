//! `teleimp record`: the recorder (processes/recorder) run in this terminal, and the
//! offline tools on recordings: `--recover FILE` rebuilds a file whose recorder died,
//! `--schemas` prints the ros2msg schema of every sample type, `--export-msgs DIR` writes
//! them as the ROS 2 package teleimp_msgs.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use clap::Parser;
use ipc_types::services::ALL;
use teleimp_recording::recover;
use teleimp_recording::schema::{self, ros2msg, schema_name};

type Error = Box<dyn std::error::Error>;

/// The offline tools of `teleimp record` (anything else goes to the recorder).
#[derive(Parser, Debug)]
#[command(name = "teleimp record")]
struct Offline {
    /// Rebuild FILE, a recording without footer (its recorder died), into --out (default
    /// FILE-recovered.mcap) and say how much of it was kept.
    #[arg(long, value_name = "FILE")]
    recover: Option<PathBuf>,
    /// With --recover: the rebuilt file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the ros2msg schema of every sample type (JSON) and exit.
    #[arg(long)]
    schemas: bool,
    /// Write the sample types as the ROS 2 interface package DIR/teleimp_msgs
    /// (package.xml, CMakeLists.txt, msg/*.msg) and exit. Built with colcon, it lets ROS 2
    /// nodes and `ros2 bag play` use the recordings (their schema names are
    /// teleimp_msgs/msg/NAME).
    #[arg(long, value_name = "DIR")]
    export_msgs: Option<PathBuf>,
}

/// The flags that make `teleimp record` an offline tool.
const OFFLINE: [&str; 3] = ["--recover", "--schemas", "--export-msgs"];

/// Runs an offline tool if `args` name one; else `None`: the recorder's turn.
pub fn offline(args: &[OsString]) -> Option<Result<(), Error>> {
    let named = |a: &OsString| {
        let a = a.to_string_lossy();
        OFFLINE
            .iter()
            .any(|f| a == *f || a.starts_with(&format!("{f}=")))
    };
    if !args.iter().any(named) {
        return None;
    }
    let run = || -> Result<(), Error> {
        let o = Offline::try_parse_from(
            std::iter::once(OsString::from("teleimp record")).chain(args.iter().cloned()),
        )?;
        if o.schemas {
            return print_schemas();
        }
        if let Some(dir) = &o.export_msgs {
            return export_msgs(dir);
        }
        match &o.recover {
            Some(input) => recover_file(input, o.out.as_deref()),
            None => Ok(()),
        }
    };
    Some(run())
}

fn print_schemas() -> Result<(), Error> {
    let types: Vec<_> = ipc_types::SAMPLE_TYPES
        .iter()
        .map(|d| {
            let services: Vec<_> = ALL
                .iter()
                .filter(|s| s.sample.name == d.name)
                .map(|s| s.name)
                .collect();
            serde_json::json!({
                "type": d.name,
                "schema_name": schema_name(d),
                "size": d.size,
                "schema": ros2msg(d),
                "services": services,
            })
        })
        .collect();
    println!("{}", serde_json::to_string_pretty(&types)?);
    Ok(())
}

fn export_msgs(dir: &Path) -> Result<(), Error> {
    let package = dir.join(schema::PACKAGE);
    let files = schema::package_files(env!("CARGO_PKG_VERSION"));
    for (relative, text) in &files {
        let path = package.join(relative);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| format!("{}: cannot create the directory: {e}", parent.display()))?;
        }
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    println!(
        "teleimp record --export-msgs: wrote {} files of the ROS 2 package {} in {}",
        files.len(),
        schema::PACKAGE,
        package.display()
    );
    Ok(())
}

fn recover_file(input: &Path, out: Option<&Path>) -> Result<(), Error> {
    let output = match out {
        Some(o) => o.to_path_buf(),
        None => {
            let stem = input
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "recording".into());
            input.with_file_name(format!("{stem}-recovered.mcap"))
        }
    };
    let r = recover(input, &output)?;
    println!(
        "teleimp record --recover: {} ({} bytes) -> {}",
        input.display(),
        r.input_bytes,
        output.display()
    );
    match &r.stopped {
        None => println!("  the file was complete: everything copied"),
        Some(reason) => println!(
            "  read {} of {} bytes, stopped: {reason}",
            r.read_bytes, r.input_bytes
        ),
    }
    println!(
        "  kept {} messages, {} metadata records, {} attachments:",
        r.messages, r.metadata, r.attachments
    );
    println!("  {:<22} {:>9} {:>9}", "SERVICE", "MESSAGES", "SECONDS");
    for (topic, (n, _, _)) in &r.channels {
        println!("  {topic:<22} {n:>9} {:>9.3}", r.span_s(topic));
    }
    Ok(())
}

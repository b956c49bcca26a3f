//! Embeds the git revision the binaries are built from (TELEIMP_GIT_REVISION), for the
//! recordings' metadata: the revision of the code that ran, not of whatever tree the binary
//! happens to sit in when it runs. "unknown" outside a git checkout or without git.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    out.status.success().then(|| text.trim().to_string())
}

fn main() {
    let rev = git(&["rev-parse", "HEAD"])
        .filter(|r| r.len() == 40 && r.chars().all(|c| c.is_ascii_hexdigit()))
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=TELEIMP_GIT_REVISION={rev}");
    // Built again when HEAD moves: a checkout (HEAD), a commit on the branch (its ref,
    // loose or packed).
    let mut watched = vec!["HEAD".to_string(), "packed-refs".to_string()];
    watched.extend(git(&["symbolic-ref", "-q", "HEAD"]));
    for name in watched {
        // Only files that exist: cargo runs a script again on every build for one that
        // does not.
        let path = git(&["rev-parse", "--git-path", &name]);
        if let Some(path) = path.filter(|p| std::path::Path::new(p).exists()) {
            println!("cargo:rerun-if-changed={path}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}

//! `laneplay validate-plugin LIB.so [--config JSON]`: the plugin conformance check. Each check of
//! `laneplay::validate` runs in a process of its own (this binary again, with `--one CHECK`), so a
//! plugin that crashes, aborts, exits or hangs fails that check, with the signal or the status,
//! and the other checks still run. A pass/fail table; exit 0 when every check passes, 1 if not.

use std::io::Read;
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use clap::Args;
use laneplay::validate::{self, Verdict};

use crate::args::Outcome;

#[derive(Args)]
pub struct ValidateArgs {
    /// The plugin library.
    lib: PathBuf,
    /// The config its instances are created with (a JSON object), for plugins that need one.
    #[arg(long, default_value = "{}")]
    config: String,
    /// Seconds one check may take before it fails as hung.
    #[arg(long, default_value_t = 30.0, value_parser = crate::args::seconds)]
    check_timeout: f64,
    /// Run one check in this process and print its verdict (what each child does).
    #[arg(long, hide = true)]
    one: Option<String>,
}

pub fn execute(args: ValidateArgs) -> Outcome {
    if let Some(check) = &args.one {
        return Ok(match validate::run_check(check, &args.lib, &args.config) {
            Verdict::Pass(found) => {
                outln!("PASS {found}");
                ExitCode::SUCCESS
            }
            Verdict::Fail(why) => {
                outln!("FAIL {why}");
                ExitCode::FAILURE
            }
        });
    }
    if !args.lib.is_file() {
        return Err(format!("{} does not exist", args.lib.display()));
    }
    let exe = std::env::current_exe().map_err(|e| format!("cannot find the laneplay binary: {e}"))?;
    outln!("validate-plugin {} (config {})", args.lib.display(), args.config);
    outln!("{:<18} {:<6} detail", "check", "result");
    let mut failed = 0;
    for check in validate::CHECKS {
        let (pass, detail) = one_check(&exe, &args, check.name)?;
        failed += usize::from(!pass);
        let mut lines = detail.lines();
        outln!(
            "{:<18} {:<6} {}",
            check.name,
            if pass { "pass" } else { "FAIL" },
            lines.next().unwrap_or_default()
        );
        for l in lines {
            outln!("{:<25} {l}", "");
        }
    }
    let total = validate::CHECKS.len();
    outln!("{} of {total} checks passed", total - failed);
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Run one check in a child process: (passed, what it found or why it failed).
fn one_check(exe: &std::path::Path, args: &ValidateArgs, name: &str) -> Result<(bool, String), String> {
    let mut child = Command::new(exe)
        .arg("validate-plugin")
        .arg(&args.lib)
        .args(["--config", &args.config, "--one", name])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run {}: {e}", exe.display()))?;
    // Read both pipes while the check runs: a plugin that prints a lot must not block on a
    // full pipe and look hung.
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut text = String::new();
            if let Some(mut p) = pipe {
                let mut bytes = Vec::new();
                let _ = p.read_to_end(&mut bytes);
                text = String::from_utf8_lossy(&bytes).into_owned();
            }
            text
        })
    };
    let out_reader = drain(child.stdout.take().map(|p| Box::new(p) as Box<dyn Read + Send>));
    let err_reader = drain(child.stderr.take().map(|p| Box::new(p) as Box<dyn Read + Send>));
    let until = Duration::try_from_secs_f64(args.check_timeout)
        .ok()
        .and_then(|d| Instant::now().checked_add(d));
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if until.is_some_and(|u| Instant::now() >= u) => {
                let _ = child.kill();
                let _ = child.wait();
                return Ok((
                    false,
                    format!("did not finish within {} s (a hang?)", args.check_timeout),
                ));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(5)),
            Err(e) => return Err(format!("cannot wait for the check: {e}")),
        }
    };
    let out = out_reader.join().unwrap_or_default();
    let err = err_reader.join().unwrap_or_default();
    let verdict = out
        .lines()
        .rev()
        .find(|l| l.starts_with("PASS ") || l.starts_with("FAIL "));
    if let Some(v) = verdict
        && status.code().is_some_and(|c| c == 0 || c == 1)
    {
        let (kind, text) = v.split_at(4);
        let rest = out.split_once(v).map_or("", |(_, r)| r).trim_end();
        let detail = format!(
            "{}{}{rest}",
            text.trim_start(),
            if rest.is_empty() { "" } else { "\n" }
        );
        return Ok((kind == "PASS", detail));
    }
    // The check's process did not get to say: the plugin ended it.
    let said = err
        .lines()
        .rev()
        .find(|l| l.starts_with("error: "))
        .map(|l| l.trim_start_matches("error: "));
    let how = match (status.signal(), status.code()) {
        (Some(sig), _) => format!("killed by signal {sig}"),
        (None, Some(code)) => format!("exited with status {code}"),
        _ => status.to_string(),
    };
    Ok((false, said.map_or(how.clone(), |s| format!("{s} ({how})"))))
}

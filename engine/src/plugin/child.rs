//! The other end of an isolated plugin: the `laneplay-plugin-host` process that loads one plugin
//! library, creates one instance and answers the host's batches (`wire` has the protocol). It
//! runs the same in-process guards (`instance`), so a plugin behaves the same in both modes;
//! what it cannot survive (a crash, `abort`, `exit`, a hang) the host sees from outside.

use std::fs::File;
use std::io::Write;
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::Path;

use laneplay_abi::ffi::{LpDecision, LpObservation};
use memmap2::MmapMut;

use super::instance::{CreateParams, PluginInstance};
use super::wire::{self, Fields, Frame, ReadError};
use super::{CallError, guard, load};

/// `laneplay-plugin-host serve LIB MEMFD`: serve until the host closes stdin. Returns the exit
/// code.
pub fn serve(args: &[String]) -> i32 {
    match args {
        [cmd, lib, memfd] if cmd == "serve" => match memfd.parse::<i32>() {
            Ok(fd) => match run(Path::new(lib), fd) {
                Ok(()) => 0,
                Err(e) => {
                    eprintln!("laneplay-plugin-host: {e}");
                    1
                }
            },
            Err(_) => usage(),
        },
        _ => usage(),
    }
}

fn usage() -> i32 {
    eprintln!(
        "laneplay-plugin-host runs one isolated plugin for laneplay (isolation = \"process\"); it is started by laneplay, not by hand\n  usage: laneplay-plugin-host serve LIB.so MEMFD"
    );
    2
}

fn run(lib: &Path, memfd: i32) -> Result<(), String> {
    guard::disable_crash_report();
    // If the host dies, so does this process, even inside a plugin that never returns.
    let _ = rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::KILL));
    // The replies go up a copy of stdout; the plugin's own prints go to stderr instead, where
    // they cannot be taken for a reply.
    // Close-on-exec: a process the plugin starts must not hold the reply pipe open, or the
    // host would not see this one end.
    let stdout = rustix::io::fcntl_dupfd_cloexec(rustix::stdio::stdout(), 3)
        .map_err(|e| format!("dup stdout: {e}"))?;
    rustix::stdio::dup2_stdout(rustix::stdio::stderr()).map_err(|e| format!("dup2: {e}"))?;
    let mut replies = File::from(stdout);
    let mut requests = std::io::stdin().lock();
    // SAFETY: the host passes the number of a memfd it created for this process and inherited
    // to it; nothing else in this process owns it.
    let shm = File::from(unsafe { OwnedFd::from_raw_fd(memfd) });
    let io = |e: std::io::Error| format!("cannot reply to the host: {e}");

    let plugin = match load::load(lib) {
        Ok(p) => p,
        Err(e) => {
            Frame::new(wire::HELLO)
                .u8(0)
                .bytes(e.to_string().as_bytes())
                .send(&mut replies)
                .map_err(io)?;
            return Ok(());
        }
    };
    let meta = serde_json::to_vec(&plugin.meta).map_err(|e| e.to_string())?;
    Frame::new(wire::HELLO)
        .u8(1)
        .bytes(&meta)
        .send(&mut replies)
        .map_err(io)?;

    let mut instance: Option<PluginInstance> = None;
    let mut map: Option<MmapMut> = None;
    let mut body = Vec::new();
    let mut decisions: Vec<LpDecision> = Vec::new();
    loop {
        match wire::read_frame_blocking(&mut requests, &mut body) {
            Ok(()) => {}
            Err(ReadError::Closed) => return Ok(()),
            Err(ReadError::Timeout) => unreachable!("a blocking read has no deadline"),
            Err(ReadError::Io(e)) => return Err(format!("cannot read from the host: {e}")),
        }
        let (tag, mut f) = Fields::of(&body)?;
        match tag {
            wire::CREATE => {
                let config = f.string()?;
                let params = CreateParams {
                    seed: f.u64()?,
                    lane_count: f.u32()?,
                    lane_width_m: f.f64()?,
                    decision_period_s: f.f64()?,
                    physics_dt_s: f.f64()?,
                };
                // The host watches this process's memory from outside.
                let reply = match PluginInstance::create(plugin, &config, params, None, None) {
                    Ok(i) => {
                        let r = Frame::new(wire::CREATED).u8(1).bytes(b"").warnings(i.warnings());
                        instance = Some(i);
                        r
                    }
                    Err(message) => Frame::new(wire::CREATED)
                        .u8(0)
                        .bytes(message.as_bytes())
                        .warnings(&[]),
                };
                reply.send(&mut replies).map_err(io)?;
            }
            wire::NAMES => {
                let n = f.u32()?;
                let names = (0..n).map(|_| f.string()).collect::<Result<Vec<_>, _>>()?;
                if let Some(i) = instance.as_mut() {
                    i.set_vehicle_names(&names);
                }
            }
            wire::DECIDE => {
                let (step, t_s, count, want_traces, shm_len) = (
                    f.u64()?,
                    f.f64()?,
                    f.u32()? as usize,
                    f.u8()? != 0,
                    f.u64()? as usize,
                );
                let instance = instance.as_mut().ok_or("decide before create")?;
                if map.as_ref().is_none_or(|m| m.len() != shm_len) {
                    // SAFETY: the memfd is shared with the host only, which does not touch it
                    // while this process works on a batch.
                    map = Some(
                        unsafe { MmapMut::map_mut(&shm) }
                            .map_err(|e| format!("cannot map the batch: {e}"))?,
                    );
                }
                let m = map.as_mut().ok_or("no batch memory")?;
                let obs_bytes = count * std::mem::size_of::<LpObservation>();
                let dec_bytes = count * std::mem::size_of::<LpDecision>();
                if obs_bytes + dec_bytes > m.len() {
                    return Err(format!(
                        "a batch of {count} does not fit the {} bytes shared",
                        m.len()
                    ));
                }
                let (obs_region, dec_region) = m.split_at_mut(obs_bytes);
                // SAFETY: the regions are page-aligned plus multiples of 8-byte-aligned structs,
                // hold `count` plain-data values each, and do not overlap.
                let observations =
                    unsafe { std::slice::from_raw_parts(obs_region.as_ptr().cast::<LpObservation>(), count) };
                decisions.resize(count, LpDecision::default());
                let result = instance.decide(step, t_s, observations, &mut decisions, want_traces);
                let mut reply = Frame::new(wire::DECIDED);
                reply = match &result {
                    Ok(()) => {
                        // SAFETY: as above; the decisions region holds `count` decisions.
                        let out = unsafe {
                            std::slice::from_raw_parts_mut(
                                dec_region.as_mut_ptr().cast::<LpDecision>(),
                                count,
                            )
                        };
                        out.copy_from_slice(&decisions);
                        reply.u8(wire::OK).bytes(b"")
                    }
                    Err(CallError::Overrun { .. }) => reply.u8(wire::OVERRUN).bytes(b""),
                    Err(e) => reply.u8(wire::STATUS).bytes(e.to_string().as_bytes()),
                };
                let traces: Vec<&[u8]> = instance.traces().messages().collect();
                reply = reply.u32(traces.len() as u32);
                for t in traces {
                    reply = reply.bytes(t);
                }
                reply
                    .warnings(instance.warnings())
                    .send(&mut replies)
                    .map_err(io)?;
            }
            other => return Err(format!("unknown request {other}")),
        }
        replies.flush().map_err(io)?;
    }
}

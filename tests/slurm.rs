//! `laneplay sweep --shards N --slurm` against a real Slurm: a single-node cluster of Debian's
//! munge, slurmctld and slurmd that the test starts (scripts/slurm-local.sh; scripts/test.sh
//! installs the packages) on ports of its own. The sweep goes out as a job array with a merge job
//! after it; a shard cancelled mid-way (`scancel`) leaves the merge undone, the same command run
//! again submits only that shard, and the merged result is byte-identical to the one-machine
//! sweep, with nothing counted twice. `--emit` writes the same files without submitting.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use laneplay_tests::*;

/// A local Slurm, stopped when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Whether Slurm's daemons are on this machine. Without them the test says it was skipped, but
/// under CI (`CI` set: `.ci/run` installs them as root through scripts/test.sh) it fails, so
/// CI makes sure it ran.
fn slurm_here() -> bool {
    let found = ["munged", "slurmctld", "slurmd", "sbatch"].iter().all(|tool| {
        Command::new("sh")
            .args(["-c", &format!("command -v {tool}")])
            .output()
            .is_ok_and(|o| o.status.success())
    });
    if !found {
        assert!(
            std::env::var_os("CI").is_none(),
            "Slurm is not installed, and CI must run this test: scripts/test.sh installs it (scripts/slurm-local.sh install, as root)"
        );
        eprintln!(
            "skipped: Slurm is not installed (scripts/slurm-local.sh install, as root: Debian's slurm-wlm and munge)"
        );
    }
    found
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let script = repo_root().join("scripts/slurm-local.sh");
        let dir = dir.join("slurm-cluster");
        let (a, b) = (free_port().to_string(), free_port().to_string());
        let o = Command::new("bash")
            .arg(&script)
            .arg("start")
            .arg(&dir)
            .args([&a, &b])
            .output()
            .expect("run scripts/slurm-local.sh");
        assert!(
            o.status.success(),
            "the local Slurm did not start (scripts/slurm-local.sh install puts Debian's slurm-wlm and munge on the machine; .ci/run does): {}{}",
            stdout(&o),
            stderr(&o)
        );
        Cluster {
            conf: dir.join("slurm.conf"),
            dir,
        }
    }

    fn command(&self, program: &Path) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn slurm(&self, tool: &str, args: &[&str]) -> Output {
        let mut c = Command::new(tool);
        c.env("SLURM_CONF", &self.conf).args(args);
        c.output().unwrap_or_else(|e| panic!("run {tool}: {e}"))
    }

    /// The jobs still queued or running, as `JOBID STATE` lines (array tasks as JOBID_K).
    fn queue(&self) -> Vec<String> {
        let o = self.slurm("squeue", &["-h", "-o", "%i %T"]);
        stdout(&o).lines().map(str::to_string).collect()
    }

    fn wait_idle(&self) {
        let deadline = Instant::now() + Duration::from_secs(300);
        while !self.queue().is_empty() {
            assert!(Instant::now() < deadline, "jobs never ended: {:?}", self.queue());
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(repo_root().join("scripts/slurm-local.sh"))
            .arg("stop")
            .arg(&self.dir)
            .output();
    }
}

fn sweep_on_slurm(cluster: &Cluster, dir: &Path, out: &Path) -> String {
    let o = cluster
        .command(&laneplay_bin())
        .current_dir(dir)
        .args([
            "sweep",
            &paper("traffic-density8.toml"),
            "--runs",
            "30",
            "--shards",
            "3",
            "--slurm",
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    stdout(&o)
}

/// The array job's id in `laneplay sweep --slurm`'s line.
fn array_job(said: &str) -> String {
    let at = said.find("array job ").expect("an array job submitted") + "array job ".len();
    said[at..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .to_string()
}

const OUTPUTS: [&str; 4] = ["runs.jsonl", "runs.csv", "summary.json", "league.csv"];

#[test]
fn a_sweep_on_slurm_resumes_a_cancelled_shard_and_merges_to_the_one_machine_result() {
    if !slurm_here() {
        return;
    }
    let dir = scratch("slurm");
    let cluster = Cluster::start(&dir);
    // Shard 2 must be cancelled while it runs. A shard of 10 runs takes a few seconds, and the
    // queue may report it RUNNING only late: when it finishes before the cancel lands, the test's
    // premise did not happen (nothing about laneplay is wrong), so it tries again in a new folder.
    let mut out = dir.join("cluster-sweep-1");
    for attempt in 1..=3 {
        out = dir.join(format!("cluster-sweep-{attempt}"));
        let said = sweep_on_slurm(&cluster, &dir, &out);
        assert!(said.contains("shards 1-3 of 3 submitted as array job"), "{said}");
        let job = array_job(&said);
        let task = format!("{job}_2");
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let queue = cluster.queue();
            if queue.iter().any(|l| l == &format!("{task} RUNNING")) {
                break;
            }
            assert!(
                Instant::now() < deadline && queue.iter().any(|l| l.starts_with(&job)),
                "shard 2 never ran: {queue:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        let o = cluster.slurm("scancel", &[&task]);
        assert!(o.status.success(), "{}", stderr(&o));
        cluster.wait_idle();
        assert!(out.join("shards/1/shard.json").is_file() && out.join("shards/3/shard.json").is_file());
        if !out.join("shards/2/shard.json").exists() {
            break;
        }
        eprintln!("attempt {attempt}: shard 2 finished before its cancel landed; again");
        assert!(attempt < 3, "shard 2 finished before its cancel in 3 attempts");
    }
    assert!(
        !out.join("results/runs.jsonl").exists(),
        "the merge waits for every shard"
    );

    // The same command again: only shard 2 goes out, then the merge.
    let said = sweep_on_slurm(&cluster, &dir, &out);
    assert!(said.contains("shards 2 of 3 submitted as array job"), "{said}");
    cluster.wait_idle();
    let merge_log = std::fs::read_to_string(out.join("slurm/merge.out")).unwrap_or_default();
    assert!(
        out.join("results/runs.jsonl").is_file(),
        "the merge ran: {merge_log}"
    );

    let here = laneplay(
        &dir,
        &[
            "sweep",
            &paper("traffic-density8.toml"),
            "--runs",
            "30",
            "--out",
            "one-machine",
        ],
    );
    assert!(here.status.success(), "{}", stderr(&here));
    for f in OUTPUTS {
        assert_eq!(
            std::fs::read(out.join("results").join(f)).unwrap(),
            std::fs::read(dir.join("one-machine").join(f)).unwrap(),
            "{f}: the sweep on Slurm and on one machine"
        );
    }
    // Once everything is done, a resubmission has nothing to run but the merge.
    let said = sweep_on_slurm(&cluster, &dir, &out);
    assert!(said.contains("all 3 shards are done"), "{said}");
    cluster.wait_idle();
}

#[test]
fn emit_writes_the_slurm_scripts_and_the_kubernetes_jobs_from_one_plan() {
    let dir = scratch("slurm-emit");
    let sweep = paper("montecarlo.toml");
    let o = laneplay(
        &dir,
        &[
            "sweep", &sweep, "--runs", "4", "--shards", "5", "--emit", "slurm", "--out", "e",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let array = std::fs::read_to_string(dir.join("e/slurm/sweep.sbatch")).unwrap();
    assert!(array.contains("#SBATCH --array=1-5"), "{array}");
    assert!(array.contains("--shard \"${SLURM_ARRAY_TASK_ID}/5\""), "{array}");
    let merge = std::fs::read_to_string(dir.join("e/slurm/merge.sbatch")).unwrap();
    assert!(
        merge.contains("merge ") && merge.contains("/e/shards/5'"),
        "{merge}"
    );

    let o = laneplay(
        &dir,
        &[
            "sweep", &sweep, "--runs", "4", "--shards", "5", "--emit", "k8s", "--out", "e",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let jobs = std::fs::read_to_string(dir.join("e/k8s/jobs.yaml")).unwrap();
    assert!(
        jobs.contains("completionMode: Indexed") && jobs.contains("completions: 5"),
        "{jobs}"
    );
    assert!(jobs.contains("$((JOB_COMPLETION_INDEX + 1))/5"), "{jobs}");

    // Usage errors: --shards without a scheduler, a scheduler without --shards, both shard kinds.
    for args in [
        vec!["sweep", &sweep, "--shards", "3"],
        vec!["sweep", &sweep, "--slurm"],
        vec!["sweep", &sweep, "--shards", "3", "--shard", "1/3", "--slurm"],
        vec!["sweep", &sweep, "--shards", "0", "--slurm"],
    ] {
        let o = laneplay(&dir, &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
}

//! A sweep as N shards on a scheduler people already have, never one of our own: a Slurm job
//! array (one task per shard, `SLURM_ARRAY_TASK_ID`) with a merge job that depends on it, or a
//! Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`) with its merge Job, both written from one
//! [`Plan`]. Resumable: the shards already done are those whose folder passes the checks `merge`
//! makes (shard.json and runs.jsonl digests, the same sweep inputs, shard K of N); only the
//! others are submitted again, so a shard cancelled mid-way is run again and none twice.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::SweepError;
use super::spec::SweepSpec;

/// Everything the scripts say: absolute paths, as the scheduler's nodes see the shared disk.
pub struct Plan {
    /// The laneplay binary the tasks run.
    pub laneplay: PathBuf,
    pub sweep: PathBuf,
    pub name: String,
    pub runs: Option<u64>,
    pub shards: u64,
    /// DIR: shards in DIR/shards/K, the merged sweep in DIR/results, scripts in DIR/slurm or
    /// DIR/k8s.
    pub out: PathBuf,
}

impl Plan {
    pub fn shard_dir(&self, k: u64) -> PathBuf {
        self.out.join("shards").join(k.to_string())
    }

    pub fn results(&self) -> PathBuf {
        self.out.join("results")
    }

    fn runs_arg(&self) -> String {
        self.runs.map_or(String::new(), |r| format!(" --runs {r}"))
    }
}

/// The shards (1-based) whose folder is missing, unfinished, or not this sweep's shard K of N.
pub fn pending(plan: &Plan, spec: &SweepSpec) -> Vec<u64> {
    (1..=plan.shards).filter(|&k| !is_done(plan, spec, k)).collect()
}

fn is_done(plan: &Plan, spec: &SweepSpec, k: u64) -> bool {
    super::read_shard(&plan.shard_dir(k)).is_ok_and(|c| {
        c.file.inputs_sha256 == spec.inputs_sha256
            && c.file.shard == k
            && c.file.shards == plan.shards
            && c.file.meta.runs_per_case == spec.meta.runs_per_case
    })
}

/// A path as one shell word.
fn quote(p: &Path) -> String {
    format!("'{}'", p.display().to_string().replace('\'', r"'\''"))
}

/// Slurm's `--array` list for shards: ranges where they run on (1-3,5,7-8).
pub fn array_list(shards: &[u64]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < shards.len() {
        let mut j = i;
        while j + 1 < shards.len() && shards[j + 1] == shards[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            shards[i].to_string()
        } else {
            format!("{}-{}", shards[i], shards[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// The array job for `pending` shards: one task per shard, its number the shard's.
pub fn slurm_array(plan: &Plan, pending: &[u64]) -> String {
    let shards_dir = plan.out.join("shards");
    format!(
        "#!/bin/bash\n\
         # Written by `laneplay sweep --slurm`: shard $SLURM_ARRAY_TASK_ID of {n} of the sweep {sweep}.\n\
         # Re-run that command to submit again only the shards that are missing or fail their digests.\n\
         #SBATCH --job-name=laneplay-{name}\n\
         #SBATCH --array={array}\n\
         #SBATCH --output={logs}/shard-%a.out\n\
         #SBATCH --cpus-per-task=1\n\
         set -euo pipefail\n\
         exec {laneplay} sweep {sweep}{runs} --jobs \"${{SLURM_CPUS_PER_TASK:-1}}\" \\\n    \
         --shard \"${{SLURM_ARRAY_TASK_ID}}/{n}\" --out {shards}/\"${{SLURM_ARRAY_TASK_ID}}\"\n",
        n = plan.shards,
        sweep = quote(&plan.sweep),
        name = plan.name,
        array = array_list(pending),
        logs = plan.out.join("slurm").display(),
        laneplay = quote(&plan.laneplay),
        runs = plan.runs_arg(),
        shards = quote(&shards_dir),
    )
}

/// The merge job: `laneplay merge` of every shard, which checks each before it joins them.
pub fn slurm_merge(plan: &Plan) -> String {
    let dirs: Vec<String> = (1..=plan.shards).map(|k| quote(&plan.shard_dir(k))).collect();
    format!(
        "#!/bin/bash\n\
         # Written by `laneplay sweep --slurm`: merges the {n} shards of {sweep} once they are all done.\n\
         #SBATCH --job-name=laneplay-{name}-merge\n\
         #SBATCH --output={logs}/merge.out\n\
         set -euo pipefail\n\
         exec {laneplay} merge {dirs} --out {results}\n",
        n = plan.shards,
        sweep = quote(&plan.sweep),
        name = plan.name,
        logs = plan.out.join("slurm").display(),
        laneplay = quote(&plan.laneplay),
        dirs = dirs.join(" "),
        results = quote(&plan.results()),
    )
}

/// A Kubernetes name: lowercase letters, digits and '-', at most 63 characters.
fn k8s_name(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    s = s.trim_matches('-').to_string();
    s.truncate(50);
    format!("laneplay-{}", if s.is_empty() { "sweep" } else { &s })
}

/// An Indexed Job (one completion per shard, `JOB_COMPLETION_INDEX` + 1 its shard) and the
/// merge Job to start once it has completed; paths are those of a volume `claim` mounted at
/// the same place in every pod (the plan's paths), `image` a container with laneplay on PATH.
pub fn k8s_jobs(plan: &Plan, image: &str, claim: &str) -> String {
    let name = k8s_name(&plan.name);
    let mount = plan.out.parent().unwrap_or(Path::new("/")).display().to_string();
    let shard_cmd = format!(
        "exec laneplay sweep {sweep}{runs} --jobs 1 --shard $((JOB_COMPLETION_INDEX + 1))/{n} --out {shards}/$((JOB_COMPLETION_INDEX + 1))",
        sweep = quote(&plan.sweep),
        runs = plan.runs_arg(),
        n = plan.shards,
        shards = quote(&plan.out.join("shards")),
    );
    let dirs: Vec<String> = (1..=plan.shards).map(|k| quote(&plan.shard_dir(k))).collect();
    let merge_cmd = format!(
        "exec laneplay merge {} --out {}",
        dirs.join(" "),
        quote(&plan.results())
    );
    let json_str = |s: &str| serde_json::to_string(s).unwrap_or_default();
    let job = |job_name: &str, indexed: bool, command: &str| {
        let indexed = if indexed {
            format!(
                "  completionMode: Indexed\n  completions: {n}\n  parallelism: {n}\n  backoffLimitPerIndex: 2\n  maxFailedIndexes: {n}\n",
                n = plan.shards
            )
        } else {
            "  backoffLimit: 2\n".to_string()
        };
        format!(
            "apiVersion: batch/v1\nkind: Job\nmetadata:\n  name: {job_name}\n  labels:\n    app.kubernetes.io/name: laneplay\nspec:\n{indexed}  template:\n    spec:\n      restartPolicy: Never\n      containers:\n        - name: laneplay\n          image: {image}\n          command: [\"sh\", \"-c\", {command}]\n          volumeMounts:\n            - name: data\n              mountPath: {mount}\n      volumes:\n        - name: data\n          persistentVolumeClaim:\n            claimName: {claim}\n",
            image = json_str(image),
            command = json_str(command),
            mount = json_str(&mount),
            claim = json_str(claim),
        )
    };
    format!(
        "# Written by `laneplay sweep --emit k8s`: shard K of {n} of {sweep} is completion index K - 1.\n# kubectl apply -f this file's first Job; once it has completed, the second merges the shards.\n{shards}---\n{merge}",
        n = plan.shards,
        sweep = plan.sweep.display(),
        shards = job(&format!("{name}-shards"), true, &shard_cmd),
        merge = job(&format!("{name}-merge"), false, &merge_cmd),
    )
}

/// The scripts of the plan for `pending`, written to DIR/slurm.
pub fn write_slurm(plan: &Plan, pending: &[u64]) -> Result<(PathBuf, PathBuf), SweepError> {
    let dir = plan.out.join("slurm");
    std::fs::create_dir_all(&dir)
        .map_err(|e| SweepError::Input(format!("cannot create {}: {e}", dir.display())))?;
    let array = dir.join("sweep.sbatch");
    let merge = dir.join("merge.sbatch");
    for (path, text) in [(&array, slurm_array(plan, pending)), (&merge, slurm_merge(plan))] {
        super::write_atomic(path, text.as_bytes()).map_err(SweepError::Input)?;
    }
    Ok((array, merge))
}

/// `sbatch --parsable ARGS...`: the job id.
fn sbatch(args: &[&str]) -> Result<String, SweepError> {
    let out = Command::new("sbatch").arg("--parsable").args(args).output().map_err(|e| {
        SweepError::Input(format!(
            "cannot run sbatch: {e}\n  help: --slurm submits with Slurm's sbatch, which must be on PATH (or write the scripts with --emit slurm)"
        ))
    })?;
    if !out.status.success() {
        return Err(SweepError::Input(format!(
            "sbatch {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints "JOBID" or "JOBID;CLUSTER".
    Ok(text.trim().split(';').next().unwrap_or_default().to_string())
}

/// What was submitted: the array job (None when every shard was already done) and the merge.
pub struct Submitted {
    pub pending: Vec<u64>,
    pub array_job: Option<String>,
    pub merge_job: String,
}

/// Write the scripts and submit them: the array of the pending shards, and the merge after it
/// (`afterok`, cancelled if a shard fails so it does not wait for ever).
pub fn submit_slurm(plan: &Plan, spec: &SweepSpec) -> Result<Submitted, SweepError> {
    let pending = pending(plan, spec);
    let (array, merge) = write_slurm(plan, &pending)?;
    let array_s = array.display().to_string();
    let merge_s = merge.display().to_string();
    let array_job = if pending.is_empty() {
        None
    } else {
        Some(sbatch(&[&array_s])?)
    };
    let merge_job = match &array_job {
        None => sbatch(&[&merge_s])?,
        Some(id) => sbatch(&[
            &format!("--dependency=afterok:{id}"),
            "--kill-on-invalid-dep=yes",
            &merge_s,
        ])?,
    };
    Ok(Submitted {
        pending,
        array_job,
        merge_job,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_lists_are_ranges() {
        assert_eq!(array_list(&[1, 2, 3, 5, 7, 8]), "1-3,5,7-8");
        assert_eq!(array_list(&[4]), "4");
        assert_eq!(array_list(&[]), "");
    }

    #[test]
    fn kubernetes_names_are_dns_labels() {
        assert_eq!(k8s_name("traffic_density8"), "laneplay-traffic-density8");
        assert_eq!(k8s_name("__"), "laneplay-sweep");
    }
}

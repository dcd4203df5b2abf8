//! An ablation as a Slurm job array (issue 22): one array task per planned run (each an
//! `imost ablate --task $SLURM_ARRAY_TASK_ID`, so the numbers are a local ablation's) and
//! a merge job that waits for the array (`afterany`) and writes the report. Scripts are
//! plain sbatch files; submitting calls `sbatch --parsable`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use imost_core::{Error, Result};

/// The `[slurm]` table of an ablation file; every key also a flag of `imost ablate`.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlurmConfig {
    /// `--partition`; default the cluster's.
    pub partition: Option<String>,
    /// `--time` of each task (Slurm's formats, such as "01:00:00"); default the partition's.
    pub time: Option<String>,
    /// `--cpus-per-task`. Default 1: a run's kernels keep to one thread.
    pub cpus: Option<u32>,
    /// `--mem` of each task (such as "4G"); default the partition's.
    pub memory: Option<String>,
    /// Tasks running at once (`--array=…%N`); default no limit.
    pub max_running: Option<usize>,
    /// Further `#SBATCH` lines, written as given (such as "--account=lab").
    pub extra: Vec<String>,
}

impl SlurmConfig {
    /// This table with every key `flags` gives replaced by the flag's value.
    pub fn overridden_by(&self, flags: &SlurmConfig) -> SlurmConfig {
        SlurmConfig {
            partition: flags.partition.clone().or_else(|| self.partition.clone()),
            time: flags.time.clone().or_else(|| self.time.clone()),
            cpus: flags.cpus.or(self.cpus),
            memory: flags.memory.clone().or_else(|| self.memory.clone()),
            max_running: flags.max_running.or(self.max_running),
            extra: self.extra.iter().chain(&flags.extra).cloned().collect(),
        }
    }
}

/// The two scripts `--slurm <dir>` writes.
#[derive(Debug, Clone)]
pub struct Scripts {
    pub array: PathBuf,
    pub merge: PathBuf,
    /// Runs in the plan: the array is `0-(runs-1)`.
    pub runs: usize,
}

/// What the scripts run: the binary, the ablation file and the flags every task repeats.
#[derive(Debug, Clone)]
pub struct Invocation {
    pub binary: PathBuf,
    pub ablation: PathBuf,
    /// `--out`, `--full`, `--textures`, `--look-at`: the same for every task and the merge.
    pub arguments: Vec<String>,
}

/// A shell word: quoted unless it is plainly safe.
fn quote(word: &str) -> String {
    if !word.is_empty() && word.chars().all(|c| c.is_ascii_alphanumeric() || "/._-=:,+@%".contains(c)) {
        word.to_owned()
    } else {
        format!("'{}'", word.replace('\'', "'\\''"))
    }
}

fn command_line(invocation: &Invocation, tail: &[&str]) -> String {
    let mut words = vec![invocation.binary.display().to_string(), "ablate".to_owned()];
    words.push(invocation.ablation.display().to_string());
    words.extend(invocation.arguments.iter().cloned());
    words.extend(tail.iter().map(|w| (*w).to_owned()));
    words
        .iter()
        .map(|w| if w == "$SLURM_ARRAY_TASK_ID" { format!("\"{w}\"") } else { quote(w) })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The `#SBATCH` header: the job's name, its log and the resources.
fn header(name: &str, log: &Path, config: &SlurmConfig, array: Option<&str>) -> String {
    let mut text = String::from("#!/bin/bash\n");
    let mut line = |option: String| writeln!(text, "#SBATCH {option}").expect("writing to a String");
    line(format!("--job-name={}", quote(name)));
    line(format!("--output={}", quote(&log.display().to_string())));
    if let Some(array) = array {
        line(format!("--array={array}"));
    }
    line(format!("--cpus-per-task={}", config.cpus.unwrap_or(1)));
    if let Some(partition) = &config.partition {
        line(format!("--partition={}", quote(partition)));
    }
    if let Some(time) = &config.time {
        line(format!("--time={}", quote(time)));
    }
    if let Some(memory) = &config.memory {
        line(format!("--mem={}", quote(memory)));
    }
    for extra in &config.extra {
        line(extra.clone());
    }
    text
}

/// The array's `--array` value for `indices` (all of them: `0-(n-1)`), with the limit.
pub fn array_spec(indices: &[usize], max_running: Option<usize>) -> String {
    let mut ranges: Vec<String> = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let start = indices[i];
        while i + 1 < indices.len() && indices[i + 1] == indices[i] + 1 {
            i += 1;
        }
        ranges.push(if indices[i] == start { start.to_string() } else { format!("{start}-{}", indices[i]) });
        i += 1;
    }
    let limit = max_running.map(|n| format!("%{n}")).unwrap_or_default();
    format!("{}{limit}", ranges.join(","))
}

/// Writes `array.sbatch` (one task per run of the plan) and `merge.sbatch` into `dir`,
/// with their logs in `dir/logs/`.
pub fn write_scripts(
    dir: &Path,
    name: &str,
    runs: usize,
    invocation: &Invocation,
    config: &SlurmConfig,
) -> Result<Scripts> {
    if runs == 0 {
        return Err(Error::InvalidInput(format!("{name}: the plan has no runs to submit")));
    }
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;
    let all: Vec<usize> = (0..runs).collect();
    let mut array = header(
        &format!("imost-{name}"),
        &logs.join("task-%a.log"),
        config,
        Some(&array_spec(&all, config.max_running)),
    );
    array.push_str("# One run of the ablation's plan (`imost ablate --plan`) per array task.\n");
    writeln!(array, "exec {}", command_line(invocation, &["--quiet", "--task", "$SLURM_ARRAY_TASK_ID"]))
        .expect("writing to a String");
    let mut merge = header(&format!("imost-{name}-merge"), &logs.join("merge.log"), config, None);
    merge.push_str("# The report from the finished runs; exits 1 naming any unfinished one.\n");
    writeln!(merge, "exec {}", command_line(invocation, &["--quiet", "--merge"])).expect("writing to a String");
    let scripts = Scripts { array: dir.join("array.sbatch"), merge: dir.join("merge.sbatch"), runs };
    for (path, text) in [(&scripts.array, &array), (&scripts.merge, &merge)] {
        imost_pipeline::report::write_atomically(path, text.as_bytes())?;
    }
    Ok(scripts)
}

/// `sbatch --parsable` with `arguments`; the job id it prints.
fn sbatch(arguments: &[String]) -> Result<String> {
    let output = Command::new("sbatch")
        .arg("--parsable")
        .args(arguments)
        .output()
        .map_err(|e| Error::InvalidInput(format!("cannot run sbatch (is Slurm installed and on PATH?): {e}")))?;
    if !output.status.success() {
        return Err(Error::InvalidInput(format!(
            "sbatch {} failed: {}",
            arguments.join(" "),
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    // `--parsable` prints "id" or "id;cluster".
    Ok(text.trim().split(';').next().unwrap_or_default().to_owned())
}

/// The two jobs a submission made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Submitted {
    pub array: String,
    pub merge: String,
    /// The array's indices.
    pub indices: Vec<usize>,
}

/// Submits the array (only `indices`, or every run) and the merge after it (`afterany`:
/// it runs whether or not a task failed, and names what did not finish).
pub fn submit(scripts: &Scripts, indices: Option<&[usize]>, max_running: Option<usize>) -> Result<Submitted> {
    let indices: Vec<usize> = indices.map_or_else(|| (0..scripts.runs).collect(), <[usize]>::to_vec);
    if indices.is_empty() {
        return Err(Error::InvalidInput("nothing to submit: every run of the plan is finished".to_owned()));
    }
    let array =
        sbatch(&[format!("--array={}", array_spec(&indices, max_running)), scripts.array.display().to_string()])?;
    let merge = sbatch(&[format!("--dependency=afterany:{array}"), scripts.merge.display().to_string()])?;
    Ok(Submitted { array, merge, indices })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_specs_join_runs_of_indices_and_carry_the_limit() {
        assert_eq!(array_spec(&[0, 1, 2, 3], None), "0-3");
        assert_eq!(array_spec(&[0, 1, 2, 3], Some(2)), "0-3%2");
        assert_eq!(array_spec(&[1, 4, 5, 6, 9], None), "1,4-6,9");
        assert_eq!(array_spec(&[7], Some(1)), "7%1");
    }

    #[test]
    fn the_scripts_run_one_task_per_run_and_merge_with_the_resources_given() {
        let dir = tempfile::tempdir().unwrap();
        let invocation = Invocation {
            binary: PathBuf::from("/opt/imost/bin/imost"),
            ablation: PathBuf::from("/lab/my ablation.toml"),
            arguments: vec!["--out".to_owned(), "/shared/out".to_owned(), "--full".to_owned()],
        };
        let table = SlurmConfig {
            partition: Some("cpu".into()),
            time: Some("02:00:00".into()),
            extra: vec!["--account=lab".into()],
            ..Default::default()
        };
        let flags = SlurmConfig { time: Some("00:30:00".into()), max_running: Some(4), ..Default::default() };
        let scripts = write_scripts(dir.path(), "bench", 12, &invocation, &table.overridden_by(&flags)).unwrap();
        let array = std::fs::read_to_string(&scripts.array).unwrap();
        for line in [
            "#SBATCH --array=0-11%4",
            "#SBATCH --partition=cpu",
            "#SBATCH --time=00:30:00",
            "#SBATCH --cpus-per-task=1",
            "#SBATCH --account=lab",
            "exec /opt/imost/bin/imost ablate '/lab/my ablation.toml' --out /shared/out --full --quiet --task \
             \"$SLURM_ARRAY_TASK_ID\"",
        ] {
            assert!(array.lines().any(|l| l == line), "{line} missing from:\n{array}");
        }
        let merge = std::fs::read_to_string(&scripts.merge).unwrap();
        assert!(merge.lines().any(|l| l.ends_with("--full --quiet --merge")), "{merge}");
        assert!(!merge.contains("--array"), "{merge}");
        assert!(write_scripts(dir.path(), "empty", 0, &invocation, &table).is_err());
    }
}

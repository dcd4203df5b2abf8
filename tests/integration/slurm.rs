//! An ablation as a Slurm job array on a real single-node cluster (issue 22): munged,
//! slurmctld and slurmd started in a temporary folder by the test and stopped by the
//! PIDs it started. The array's results equal a local `imost ablate` of the same file to
//! the last digit (timings aside); a cancelled task is named by the merge and completed
//! by `--resubmit`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use crate::common::{family_ablation, fast_variant, first_difference, results_without_timings};

/// A one-node Slurm cluster in a temporary folder.
struct Cluster {
    dir: tempfile::TempDir,
    conf: PathBuf,
    /// munged, slurmctld, slurmd, as started.
    pids: Vec<(String, u32)>,
}

fn run_checked(command: &mut Command) -> Output {
    let output = command.output().unwrap_or_else(|e| panic!("{command:?}: {e}"));
    assert!(output.status.success(), "{command:?}: {}", String::from_utf8_lossy(&output.stderr));
    output
}

fn read_pid(path: &Path) -> u32 {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(pid) = std::fs::read_to_string(path).ok().and_then(|t| t.trim().parse().ok()) {
            return pid;
        }
        assert!(Instant::now() < deadline, "no pid file {}", path.display());
        std::thread::sleep(Duration::from_millis(100));
    }
}

impl Cluster {
    fn start() -> Self {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        let munge = root.join("munge");
        std::fs::create_dir_all(&munge).unwrap();
        std::fs::set_permissions(&munge, std::fs::Permissions::from_mode(0o711)).unwrap();
        let key = munge.join("munge.key");
        run_checked(Command::new("mungekey").arg("--create").arg(format!("--keyfile={}", key.display())));
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        let socket = munge.join("munge.socket");
        run_checked(
            Command::new("munged")
                .arg("--force")
                .arg(format!("--socket={}", socket.display()))
                .arg(format!("--key-file={}", key.display()))
                .arg(format!("--pid-file={}", munge.join("munged.pid").display()))
                .arg(format!("--log-file={}", munge.join("munged.log").display()))
                .arg(format!("--seed-file={}", munge.join("munge.seed").display())),
        );
        let mut pids = vec![("munged".to_owned(), read_pid(&munge.join("munged.pid")))];
        let host = String::from_utf8(run_checked(Command::new("hostname").arg("-s")).stdout).unwrap().trim().to_owned();
        let cpus = std::thread::available_parallelism().map_or(1, usize::from);
        let available_mib = std::fs::read_to_string("/proc/meminfo")
            .unwrap()
            .lines()
            .find_map(|l| {
                l.strip_prefix("MemAvailable:").and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            })
            .unwrap()
            / 1024;
        for folder in ["state", "spool", "log"] {
            std::fs::create_dir_all(root.join(folder)).unwrap();
        }
        let path = |name: &str| root.join(name).display().to_string();
        let conf = root.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=imost-test\nSlurmctldHost={host}\nSlurmUser=root\nSlurmdUser=root\n\
                 AuthType=auth/munge\nAuthInfo=socket={socket}\nCredType=cred/munge\n\
                 StateSaveLocation={state}\nSlurmdSpoolDir={spool}\nSlurmctldPidFile={ctld_pid}\n\
                 SlurmdPidFile={d_pid}\nSlurmctldLogFile={ctld_log}\nSlurmdLogFile={d_log}\n\
                 ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nJobAcctGatherType=jobacct_gather/none\n\
                 AccountingStorageType=accounting_storage/none\nSelectType=select/cons_tres\n\
                 SelectTypeParameters=CR_Core\nMpiDefault=none\nReturnToService=2\n\
                 NodeName={host} CPUs={cpus} RealMemory={memory} State=UNKNOWN\n\
                 PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
                socket = socket.display(),
                state = path("state"),
                spool = path("spool"),
                ctld_pid = path("slurmctld.pid"),
                d_pid = path("slurmd.pid"),
                ctld_log = path("log/slurmctld.log"),
                d_log = path("log/slurmd.log"),
                memory = available_mib * 3 / 4,
            ),
        )
        .unwrap();
        let mut cluster = Self { dir, conf, pids: Vec::new() };
        run_checked(cluster.command("slurmctld").arg("-i"));
        pids.push(("slurmctld".to_owned(), read_pid(&cluster.dir.path().join("slurmctld.pid"))));
        run_checked(&mut cluster.command("slurmd"));
        pids.push(("slurmd".to_owned(), read_pid(&cluster.dir.path().join("slurmd.pid"))));
        cluster.pids = pids;
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let state = cluster.command("sinfo").args(["-h", "-N", "-o", "%t"]).output().unwrap();
            if String::from_utf8_lossy(&state.stdout).trim() == "idle" {
                break;
            }
            assert!(Instant::now() < deadline, "the node never came up: {}", cluster.log("log/slurmd.log"));
            std::thread::sleep(Duration::from_millis(250));
        }
        cluster
    }

    /// `program` with this cluster's `SLURM_CONF`.
    fn command(&self, program: &str) -> Command {
        let mut command = Command::new(program);
        command.env("SLURM_CONF", &self.conf);
        command
    }

    fn log(&self, relative: &str) -> String {
        std::fs::read_to_string(self.dir.path().join(relative)).unwrap_or_default()
    }

    /// Waits until none of `jobs` is pending or running.
    fn wait(&self, jobs: &[&str]) {
        let deadline = Instant::now() + Duration::from_secs(600);
        loop {
            let output = self.command("squeue").args(["-h", "-o", "%i", "-j", &jobs.join(",")]).output().unwrap();
            if !output.status.success() || String::from_utf8_lossy(&output.stdout).trim().is_empty() {
                return;
            }
            assert!(Instant::now() < deadline, "jobs {jobs:?} still queued: {}", self.log("log/slurmctld.log"));
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = self.command("scancel").args(["--user", "root"]).output();
        // slurmd, then slurmctld, then munged: the reverse of their start.
        for (name, pid) in self.pids.iter().rev() {
            let stopped = Command::new("kill").arg(pid.to_string()).status().is_ok_and(|s| s.success());
            if !stopped {
                eprintln!("could not stop {name} ({pid})");
            }
        }
    }
}

/// The job ids `imost ablate --submit` printed.
fn job_ids(stdout: &str) -> (String, String) {
    let line = stdout.lines().find(|l| l.starts_with("submitted array job")).expect("a submission line");
    let words: Vec<&str> = line.split_whitespace().collect();
    let after = |word: &str| words[words.iter().position(|w| *w == word).unwrap() + 1].to_owned();
    (after("job"), words[words.iter().position(|w| *w == "merge").unwrap() + 2].to_owned())
}

#[test]
#[ignore = "needs Slurm: apt-get install -y slurm-wlm munge (CI installs it)"]
fn an_ablation_as_a_job_array_merges_into_the_local_numbers_and_resubmits_what_failed() {
    let dir = tempfile::tempdir().unwrap();
    fast_variant(dir.path());
    let ablation = family_ablation(dir.path(), "[slurm]\ncpus = 1\nmax_running = 1\n");
    let imost = |args: &[&str], cluster: Option<&Cluster>| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_imost"));
        if let Some(cluster) = cluster {
            command.env("SLURM_CONF", &cluster.conf);
        }
        command.args(args).output().unwrap()
    };
    let local = dir.path().join("local");
    let output = imost(&["ablate", ablation.to_str().unwrap(), "--out", local.to_str().unwrap(), "--quiet"], None);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));

    let cluster = Cluster::start();
    let (out, scripts) = (dir.path().join("cluster"), dir.path().join("slurm"));
    let base =
        ["ablate", ablation.to_str().unwrap(), "--out", out.to_str().unwrap(), "--slurm", scripts.to_str().unwrap()];
    let output = imost(&[&base[..], &["--submit"]].concat(), Some(&cluster));
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
    let (array, merge) = job_ids(&stdout);
    // One task at a time: task 2 is still pending when it is cancelled.
    run_checked(cluster.command("scancel").arg(format!("{array}_2")));
    cluster.wait(&[&array, &merge]);
    let merge_log = std::fs::read_to_string(scripts.join("logs/merge.log")).unwrap();
    assert!(merge_log.contains("not merged: run 2 (wvn-fifo / base / seed 1 / validation-1)"), "{merge_log}");
    assert!(merge_log.contains("(3 runs merged, 1 not finished)"), "{merge_log}");

    let output = imost(&[&base[..], &["--resubmit"]].concat(), Some(&cluster));
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(output.status.success() && stdout.contains("(1 tasks)"), "{stdout}");
    let (array, merge) = job_ids(&stdout);
    cluster.wait(&[&array, &merge]);
    let merge_log = std::fs::read_to_string(scripts.join("logs/merge.log")).unwrap();
    assert!(merge_log.contains("(4 runs merged, 0 not finished)"), "{merge_log}");
    let (on_cluster, here) = (results_without_timings(&out), results_without_timings(&local));
    assert_eq!(first_difference(&on_cluster, &here, ""), None);
}

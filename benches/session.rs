//! Session soak (issue 21, item 4): a 20 000-frame stream through `Session::observe` with
//! the embedded default, frames at 320×240 from a rendered validation walk replayed in
//! order over and over (its scenes recur), the poses drifting (each lap is shifted and
//! turned a little, so the trajectory never repeats), and a bad frame slipped in every
//! 500 (another size, a non-finite pose, a stamp going back in turn) that must be refused
//! while the stream goes on. Every 1 000 frames it prints the process's resident memory,
//! its peak, the memory's nodes and bytes, the frames waiting and learnt, and the
//! throughput of the last 1 000; last, a summary line. The resident memory must level
//! off once the memory's clusters are full.
//!
//! `cargo xtask bench session` (`SOAK_FRAMES` to change the length; `SOAK_OUT` writes the
//! curve as CSV).

use std::time::Instant;

use imost::core::config::PipelineConfig;
use imost::core::walk::Walk;
use imost::core::{Pose, RgbImage};
use imost::pipeline::{Session, SessionOptions};

/// A field of `/proc/self/status` in MiB (`VmRSS`, `VmHWM`).
fn status_mib(field: &str) -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

/// The lap's drift: lap `n` is turned by a few degrees about the vertical and moved on.
fn drifted(pose: &Pose, lap: usize) -> Pose {
    let angle = 0.05 * lap as f64;
    let turn = Pose::rotation(nalgebra::Vector3::z() * angle);
    let mut moved = turn * pose;
    moved.translation.vector.x += 500.0 * lap as f64;
    moved
}

fn main() {
    let frames: usize = std::env::var("SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000);
    let scratch = tempfile::tempdir().expect("a temporary folder");
    let walk_dir = scratch.path().join("walk");
    imost::sim::builtin_walk("validation-1")
        .expect("the validation walk resolves")
        .scaled(320, 240, 0.25)
        .render(&walk_dir, None)
        .expect("the walk renders");
    let walk = Walk::open(&walk_dir).expect("the rendered walk opens");
    let train: Vec<(RgbImage, Pose, f64)> = walk
        .train_frames()
        .map(|f| (walk.load_image(f).expect("a rendered image"), f.world_from_base, f.timestamp_s))
        .collect();
    let lap_seconds = train.last().map_or(1.0, |(_, _, s)| s + 1.0);
    let config = PipelineConfig::from_toml(imost::DEFAULT_CONFIG, "embedded default").expect("the embedded default");
    let mut session = Session::new(&config, walk.meta.clone(), SessionOptions::default()).expect("a session");
    println!(
        "session soak: {frames} frames at 320×240 through observe, the embedded default, {} frames a lap of `validation-1`",
        train.len()
    );
    println!(
        "{:>7} {:>8} {:>8} {:>6} {:>8} {:>8} {:>8} {:>9}",
        "frames", "RSS MiB", "peak MiB", "nodes", "waiting", "learnt", "refused", "frames/s"
    );
    let mut csv = String::from("frames,rss_mib,peak_mib,nodes,waiting,learnt,refused,frames_per_second\n");
    let (mut refused, mut bad_accepted) = (0usize, 0usize);
    let started = Instant::now();
    let mut window = Instant::now();
    let small = RgbImage::new(160, 120);
    for i in 0..frames {
        let lap = i / train.len();
        let (image, pose, stamp) = &train[i % train.len()];
        let (pose, stamp) = (drifted(pose, lap), lap as f64 * lap_seconds + stamp);
        if i > 0 && i % 500 == 0 {
            let bad = match (i / 500) % 3 {
                0 => session.observe(&small, pose, stamp),
                1 => {
                    let mut nan = pose;
                    nan.translation.vector.y = f64::NAN;
                    session.observe(image, nan, stamp)
                }
                _ => session.observe(image, pose, stamp - 1e3),
            };
            match bad {
                Err(_) => refused += 1,
                Ok(_) => bad_accepted += 1,
            }
        }
        let prediction = session.observe(image, pose, stamp).expect("a good frame is taken");
        assert_eq!(prediction.traversability.values().len(), (image.width() * image.height()) as usize);
        if (i + 1) % 1_000 == 0 || i + 1 == frames {
            let report = session.report().expect("the session runs");
            let (observed, handed_on) = session.counts();
            let in_window = (i + 1) - (i / 1_000) * 1_000;
            let per_second = in_window as f64 / window.elapsed().as_secs_f64();
            window = Instant::now();
            let nodes: usize = session.clusters().iter().map(|c| c.nodes.len()).sum();
            let row = [
                (i + 1) as f64,
                status_mib("VmRSS:"),
                status_mib("VmHWM:"),
                nodes as f64,
                (observed - handed_on) as f64,
                report.train_frames as f64,
                refused as f64,
                per_second,
            ];
            println!(
                "{:>7} {:>8.0} {:>8.0} {:>6} {:>8} {:>8} {:>8} {:>9.1}",
                row[0], row[1], row[2], nodes, row[4], row[5], row[6], row[7]
            );
            csv.push_str(&row.iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>().join(","));
            csv.push('\n');
        }
    }
    session.flush().expect("the waiting frames are handed on");
    session.settle().expect("every frame is learnt from");
    let report = session.report().expect("the session runs");
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "summary: {frames} frames in {seconds:.0} s ({:.1} frames/s observed); {} learnt, {} nodes offered, {} steps, \
         {} supervised early, {} dropped; {refused} bad frames refused, {bad_accepted} taken; peak RSS {:.0} MiB",
        frames as f64 / seconds,
        report.train_frames,
        report.nodes_offered,
        report.learner_steps,
        report.supervised_early,
        report.supervision_dropped,
        status_mib("VmHWM:")
    );
    if let Ok(path) = std::env::var("SOAK_OUT") {
        std::fs::write(&path, csv).expect("SOAK_OUT is writable");
    }
    assert_eq!(bad_accepted, 0, "every bad frame must be refused");
}

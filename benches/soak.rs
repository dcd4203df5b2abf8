//! Soak: a 20 000-frame stream through IDM with a cluster bound, the memory's share of
//! the online loop (insert, sample a batch, report losses) on nodes of the embedded
//! extractor's width, from scenes that recur and drift. Prints the stored nodes, the
//! memory's own byte count and the process's peak RSS every 2 000 frames: all three
//! must level off once every scene has filled its clusters.
//!
//! `cargo bench -p imost --bench soak` (`SOAK_FRAMES` to change the length).

use imost::core::init::rng_for;
use imost::core::node::{NodeStats, PixelSamples};
use imost::core::{ImageNode, Label, Memory, Pose};
use imost::memories::{Idm, IdmConfig};
use rand::Rng;

const CHANNELS: usize = 28;
const PIXELS_PER_NODE: usize = 1024;
const SCENES: usize = 12;

/// The process's peak resident set, KiB (Linux `VmHWM`).
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse().ok())
}

/// Frame `i`: scene `(i / 500) % SCENES`, features around the scene's centre with a slow drift.
fn node(i: usize, rng: &mut impl Rng) -> ImageNode {
    let scene = (i / 500) % SCENES;
    let drift = (i % 500) as f32 / 500.0;
    let mean: Vec<f32> = (0..CHANNELS).map(|c| ((scene * 7 + c) % 11) as f32 * 0.3 + drift * 0.2).collect();
    let features: Vec<f32> =
        (0..PIXELS_PER_NODE * CHANNELS).map(|k| mean[k % CHANNELS] + rng.random_range(-0.2f32..0.2)).collect();
    let labels = (0..PIXELS_PER_NODE).map(|k| if k % 3 == 0 { Label::Unknown } else { Label::Traversable }).collect();
    ImageNode {
        id: i as u64,
        scene: format!("scene{scene}"),
        world_from_base: Pose::translation(i as f64 * 0.1, 0.0, 0.45),
        travel_m: i as f64 * 0.1,
        stats: NodeStats { mean, std: vec![0.2; CHANNELS], pixel_count: PIXELS_PER_NODE },
        samples: PixelSamples::new(CHANNELS, features, labels).expect("rows × channels"),
    }
}

fn main() {
    let frames: usize = std::env::var("SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000);
    let config = IdmConfig { capacity: 20, ..IdmConfig::default() };
    let mut memory = Idm::new(config);
    let mut rng = rng_for(0, "soak.nodes");
    let mut sample_rng = rng_for(0, "soak.sample");
    let started = std::time::Instant::now();
    println!("{:>7} {:>6} {:>9} {:>10} {:>12} {:>8}", "frames", "nodes", "clusters", "memory MiB", "peak RSS MiB", "s");
    for i in 0..frames {
        memory.insert(node(i, &mut rng));
        let losses: Vec<_> =
            memory.sample(8, &mut sample_rng).iter().map(|n| (n.id, rng.random_range(0.1f32..1.0))).collect();
        memory.report_losses(&losses);
        if (i + 1) % 2_000 == 0 || i + 1 == frames {
            println!(
                "{:>7} {:>6} {:>9} {:>10.1} {:>12.1} {:>8.1}",
                i + 1,
                memory.len(),
                memory.clusters().len(),
                memory.memory_bytes() as f64 / (1 << 20) as f64,
                peak_rss_kib().map_or(f64::NAN, |k| k as f64 / 1024.0),
                started.elapsed().as_secs_f64()
            );
        }
    }
}

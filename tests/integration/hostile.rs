//! The hostile-input corpus: broken walks and absurd configs, each with the error it
//! must produce (naming the file, line, column or key), and never a panic. Each case
//! starts from a valid tiny walk or config and breaks one thing.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use crate::common::{edit_line, repo_file, tiny_walk};
use imost::core::config::PipelineConfig;
use imost::core::walk::Walk;
use imost::pipeline::{RunOptions, run};

/// Field `column` (0-based) of `frames.csv` line `line` set to `value`.
fn set_field(walk: &Path, line: usize, column: usize, value: &str) {
    edit_line(&walk.join("frames.csv"), line, |l| {
        let mut fields: Vec<String> = l.split(',').map(str::to_owned).collect();
        fields[column] = value.to_owned();
        fields.join(",")
    });
}

/// The error of opening and running `walk` with the fast FIFO variant.
fn walk_error(walk: &Path) -> String {
    let config = PipelineConfig::from_toml(
        &std::fs::read_to_string(repo_file("configs/wvn-fifo.toml")).unwrap(),
        "wvn-fifo.toml",
    )
    .unwrap();
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let walk = Walk::open(walk)?;
        let out = walk.root().join("../out");
        run(&config, &walk, &RunOptions::quiet(out)).map(|_| ())
    }));
    match outcome {
        Ok(Ok(())) => panic!("{} was accepted", walk.display()),
        Ok(Err(error)) => error.to_string(),
        Err(_) => panic!("{} made the pipeline panic", walk.display()),
    }
}

#[test]
fn every_broken_walk_is_refused_with_the_place_of_the_fault() {
    let dir = tempfile::tempdir().unwrap();
    let pristine = tiny_walk(dir.path());
    // Frames.csv: line 1 is the header, line k + 2 is frame k.
    type Breakage = (&'static str, fn(&Path), &'static [&'static str]);
    let cases: [Breakage; 11] = [
        (
            "truncated image",
            |w| {
                let image = w.join("images/000003.png");
                let bytes = std::fs::read(&image).unwrap();
                std::fs::write(&image, &bytes[..bytes.len() / 2]).unwrap();
            },
            &["000003.png", "cannot decode image", "frames.csv line 5"],
        ),
        (
            "zero-byte image",
            |w| std::fs::write(w.join("images/000004.png"), b"").unwrap(),
            &["000004.png", "cannot decode image", "line 6"],
        ),
        (
            "missing image",
            |w| std::fs::remove_file(w.join("images/000005.png")).unwrap(),
            &["000005.png", "cannot read image", "line 7"],
        ),
        (
            "image of the wrong size",
            |w| {
                image::RgbImage::new(40, 30).save(w.join("images/000006.png")).unwrap();
            },
            &["000006.png", "is 40×30, but walk.toml's camera is 80×60"],
        ),
        (
            "mask of the wrong size",
            |w| {
                let csv = std::fs::read_to_string(w.join("frames.csv")).unwrap();
                let mask = csv
                    .lines()
                    .skip(1)
                    .find_map(|l| l.split(',').nth(5).filter(|m| !m.is_empty()).map(str::to_owned))
                    .unwrap();
                image::GrayImage::new(80, 59).save(w.join(mask)).unwrap();
            },
            &["mask listed on frames.csv line", "is 80×59"],
        ),
        ("non-unit quaternion", |w| set_field(w, 4, 12, "2.0"), &["frames.csv line 4, column `qw`", "unit norm"]),
        ("NaN quaternion", |w| set_field(w, 4, 9, "NaN"), &["frames.csv line 4, column `qx`", "finite"]),
        (
            "timestamps going backwards",
            |w| set_field(w, 6, 1, "0.0001"),
            &["frames.csv line 6, column `timestamp_s`", "must not go backwards"],
        ),
        (
            "unknown split",
            |w| set_field(w, 3, 2, "validation"),
            &["line 3, column `split`", "`train`, `test` or `probe`"],
        ),
        (
            "walk.toml of another format",
            |w| {
                let path = w.join("walk.toml");
                let text = std::fs::read_to_string(&path).unwrap().replace("imost-walk/1", "imost-walk/9");
                std::fs::write(path, text).unwrap();
            },
            &["walk.toml", "`format`", "imost-walk/9"],
        ),
        (
            "negative focal length",
            |w| {
                let path = w.join("walk.toml");
                let text = std::fs::read_to_string(&path).unwrap();
                let text: String = text
                    .lines()
                    .map(|l| if l.starts_with("fx =") { "fx = -10.0".to_owned() } else { l.to_owned() } + "\n")
                    .collect();
                std::fs::write(path, text).unwrap();
            },
            &["walk.toml", "camera.fx", "positive"],
        ),
    ];
    for (k, (name, breakage, expected)) in cases.iter().enumerate() {
        let walk = dir.path().join(format!("case{k}/walk"));
        copy_dir(&pristine, &walk);
        breakage(&walk);
        let message = walk_error(&walk);
        for part in *expected {
            assert!(message.contains(part), "{name}: `{part}` missing from: {message}");
        }
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn every_absurd_config_is_refused_naming_its_key() {
    let base = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    let knn = std::fs::read_to_string(repo_file("configs/imost-wo-sam.toml")).unwrap();
    let fifo = std::fs::read_to_string(repo_file("configs/imost-wo-idm.toml")).unwrap();
    assert!(
        base.contains("working_width = 640\ndownscale = \"nearest\""),
        "the cases below edit the shipped [resolution]"
    );
    let resolution = |value: &str| base.replace("working_width = 640", &format!("working_width = {value}"));
    let cases: [(&str, String, &str); 18] = [
        ("λ = 0", base.replace("lambda = 1.0", "lambda = 0.0"), "`memory.lambda`: must be a positive number"),
        ("λ < 0", base.replace("lambda = 1.0", "lambda = -1.0"), "`memory.lambda`"),
        ("IDM capacity 0", base.replace("capacity = 20", "capacity = 0"), "`memory.capacity`: must be at least 1"),
        ("FIFO capacity 0", fifo.replace("capacity = 150", "capacity = 0"), "`memory.capacity`"),
        ("k = 0", knn.replace("kind = \"knn\"", "kind = \"knn\"\nclusters = 0"), "`annotator.clusters`"),
        (
            "negative learning rate",
            base.replace("learning_rate = 0.005", "learning_rate = -0.001"),
            "`learner.learning_rate`",
        ),
        ("NaN learning rate", base.replace("learning_rate = 0.005", "learning_rate = nan"), "`learner.learning_rate`"),
        ("zero steps per batch", base.replace("batch_nodes = 8", "batch_nodes = 0"), "`online.batch_nodes`"),
        ("negative d_max", base.replace("d_max_m = 5.0", "d_max_m = -5.0"), "`online.d_max_m`"),
        ("unknown key", base.replace("capacity = 20", "capacity = 20\ncapactiy = 3"), "unknown field `capactiy`"),
        ("unknown kind", base.replace("kind = \"idm\"", "kind = \"lru\""), "`memory.kind`"),
        ("not TOML", "seed = [".to_owned(), "absurd.toml"),
        (
            "unknown threshold rule",
            base.replace("threshold = \"otsu\"", "threshold = \"median\""),
            "`decision.threshold`: unknown variant `median`",
        ),
        (
            "threshold bounds reversed",
            base.replace("threshold = \"otsu\"", "lowest = 0.9\nhighest = 0.1"),
            "`decision.lowest`",
        ),
        (
            "unknown downscale",
            base.replace("downscale = \"nearest\"", "downscale = \"bicubic\""),
            "`resolution.downscale`: unknown variant `bicubic`",
        ),
        ("working width 0", resolution("0"), "`resolution.working_width`: must be at least 16 pixels"),
        ("negative working width", resolution("-320"), "`resolution.working_width`: must be at least 16"),
        (
            "unknown working width",
            resolution("\"full\""),
            "`resolution.working_width`: expected a width in pixels or \"input\", found \"full\"",
        ),
    ];
    for (name, text, expected) in cases {
        let message = match PipelineConfig::from_toml(&text, "absurd.toml").and_then(|c| c.build().map(|_| ())) {
            Ok(()) => panic!("{name}: accepted"),
            Err(error) => error.to_string(),
        };
        assert!(message.contains(expected), "{name}: `{expected}` missing from: {message}");
        assert!(message.starts_with("absurd.toml"), "{name}: the file is not named: {message}");
    }
}

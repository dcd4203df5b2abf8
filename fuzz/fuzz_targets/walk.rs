//! Fuzzes the walk reader: the input, split at its first NUL into `walk.toml` and
//! `frames.csv` (and the rest as a frame's image), must open or fail with an error.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut parts = data.splitn(3, |&b| b == 0);
    let (toml, csv, image) = (parts.next().unwrap_or_default(), parts.next().unwrap_or_default(), parts.next());
    let Ok(dir) = tempfile::tempdir() else { return };
    let root = dir.path();
    if std::fs::write(root.join("walk.toml"), toml).is_err() || std::fs::write(root.join("frames.csv"), csv).is_err() {
        return;
    }
    let Ok(walk) = imost_core::walk::Walk::open(root) else { return };
    if let (Some(image), Some(frame)) = (image, walk.frames.first()) {
        if let Some(parent) = root.join(&frame.image).parent() {
            let _ = std::fs::create_dir_all(parent);
        }
        let _ = std::fs::write(root.join(&frame.image), image);
        let _ = walk.load_image(frame);
        let _ = walk.load_mask(frame);
    }
});

//! The walk format, version 1 (`imost-walk/1`): a folder with `walk.toml`, `frames.csv`,
//! images, optional ground-truth masks and, for probe frames, optional masks of what no
//! train frame shows. Readers here refuse malformed input with the file, line and column;
//! the writer is what the simulator and importers use.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use image::RgbImage;

use crate::error::{Error, Result};
use crate::geometry::{PinholeCamera, Pose, PoseToml, pose_from_parts, rotation_xyzw};
use crate::mask::Mask;

/// The `format` value of version 1.
pub const WALK_FORMAT: &str = "imost-walk/1";
/// The header of `frames.csv`; the last column, `novel`, may be left out.
pub const FRAMES_HEADER: [&str; 14] =
    ["index", "timestamp_s", "split", "scene", "image", "mask", "tx", "ty", "tz", "qx", "qy", "qz", "qw", "novel"];

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct WalkToml {
    format: String,
    name: String,
    camera: CameraToml,
    robot: RobotToml,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraToml {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    base_from_camera: PoseToml,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotToml {
    base_from_footprint: PoseToml,
    footprint_width_m: f64,
}

/// The checked content of `walk.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct WalkMeta {
    pub name: String,
    pub camera: PinholeCamera,
    pub base_from_camera: Pose,
    pub base_from_footprint: Pose,
    pub footprint_width_m: f64,
}

/// Whether a frame is learnt from or held out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Streamed and learnt from.
    Train,
    /// Held out: evaluated, never trained on, not part of the trajectory.
    Test,
    /// Held out like `test`, and showing what no train frame shows (objects, materials, a
    /// scene never walked): scored apart from the test frames, on its `novel` pixels.
    Probe,
}

impl Split {
    fn as_str(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Test => "test",
            Self::Probe => "probe",
        }
    }
}

/// One row of `frames.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub index: u64,
    pub timestamp_s: f64,
    pub split: Split,
    pub scene: String,
    /// Image path relative to the walk folder.
    pub image: PathBuf,
    /// Ground-truth mask path relative to the walk folder, if any.
    pub mask: Option<PathBuf>,
    pub world_from_base: Pose,
    /// Mask of the pixels that no train frame shows (255) relative to the walk folder, if any.
    pub novel: Option<PathBuf>,
    /// Line of `frames.csv` this frame came from (1 is the header).
    pub line: u64,
}

/// An opened walk: its metadata and frames, with images loaded on demand.
#[derive(Debug, Clone)]
pub struct Walk {
    root: PathBuf,
    pub meta: WalkMeta,
    pub frames: Vec<Frame>,
}

impl Walk {
    /// Reads and checks `walk.toml` and `frames.csv` under `root`.
    pub fn open(root: &Path) -> Result<Self> {
        let meta = read_meta(&root.join("walk.toml"))?;
        let frames = read_frames(&root.join("frames.csv"))?;
        Ok(Self { root: root.to_owned(), meta, frames })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The train frames, in stream order.
    pub fn train_frames(&self) -> impl Iterator<Item = &Frame> {
        self.frames.iter().filter(|f| f.split == Split::Train)
    }

    /// The held-out test frames.
    pub fn test_frames(&self) -> impl Iterator<Item = &Frame> {
        self.frames.iter().filter(|f| f.split == Split::Test)
    }

    /// The held-out probe frames: what no train frame shows.
    pub fn probe_frames(&self) -> impl Iterator<Item = &Frame> {
        self.frames.iter().filter(|f| f.split == Split::Probe)
    }

    /// Scene labels in order of first appearance.
    pub fn scenes(&self) -> Vec<String> {
        let mut scenes: Vec<String> = Vec::new();
        for frame in &self.frames {
            if !scenes.contains(&frame.scene) {
                scenes.push(frame.scene.clone());
            }
        }
        scenes
    }

    /// Decodes a frame's image, refusing corrupt files and images whose size is not the
    /// camera's.
    pub fn load_image(&self, frame: &Frame) -> Result<RgbImage> {
        let path = self.root.join(&frame.image);
        let bytes = fs::read(&path).map_err(|e| {
            Error::parse(&path, None, None, format!("cannot read image listed on frames.csv line {}: {e}", frame.line))
        })?;
        let decoded = image::load_from_memory(&bytes).map_err(|e| {
            Error::parse(
                &path,
                None,
                None,
                format!("cannot decode image listed on frames.csv line {}: {e}", frame.line),
            )
        })?;
        let rgb = decoded.to_rgb8();
        self.check_size(&path, frame, "image", rgb.width(), rgb.height())?;
        Ok(rgb)
    }

    /// Reads a frame's ground-truth mask, if it has one.
    pub fn load_mask(&self, frame: &Frame) -> Result<Option<Mask>> {
        let Some(relative) = &frame.mask else {
            return Ok(None);
        };
        let path = self.root.join(relative);
        let mask = Mask::read_ground_truth(&path).map_err(|e| match e {
            Error::Io { source, .. } => Error::parse(
                &path,
                None,
                None,
                format!("cannot read mask listed on frames.csv line {}: {source}", frame.line),
            ),
            other => other,
        })?;
        self.check_size(&path, frame, "mask", mask.width() as u32, mask.height() as u32)?;
        Ok(Some(mask))
    }

    /// Reads a frame's mask of never-seen pixels (true where no train frame shows the
    /// surface), if it has one: an 8-bit PNG of 255 and 0.
    pub fn load_novel(&self, frame: &Frame) -> Result<Option<Vec<bool>>> {
        let Some(relative) = &frame.novel else {
            return Ok(None);
        };
        let path = self.root.join(relative);
        let fail = |message: String| Error::parse(&path, None, None, message);
        let bytes = fs::read(&path)
            .map_err(|e| fail(format!("cannot read novel mask listed on frames.csv line {}: {e}", frame.line)))?;
        let gray = image::load_from_memory(&bytes)
            .map_err(|e| fail(format!("cannot decode novel mask listed on frames.csv line {}: {e}", frame.line)))?
            .to_luma8();
        self.check_size(&path, frame, "novel mask", gray.width(), gray.height())?;
        gray.as_raw()
            .iter()
            .map(|&v| match v {
                255 => Ok(true),
                0 => Ok(false),
                other => Err(fail(format!("a novel mask holds 0 and 255 only, found {other}"))),
            })
            .collect::<Result<Vec<bool>>>()
            .map(Some)
    }

    fn check_size(&self, path: &Path, frame: &Frame, what: &str, width: u32, height: u32) -> Result<()> {
        let camera = &self.meta.camera;
        if (width, height) != (camera.width, camera.height) {
            return Err(Error::parse(
                path,
                None,
                None,
                format!(
                    "{what} listed on frames.csv line {} is {width}×{height}, but walk.toml's camera is {}×{}",
                    frame.line, camera.width, camera.height
                ),
            ));
        }
        Ok(())
    }
}

impl WalkMeta {
    /// Reads and checks a `walk.toml`: the camera and robot a live session needs.
    pub fn read(path: &Path) -> Result<Self> {
        read_meta(path)
    }
}

fn read_meta(path: &Path) -> Result<WalkMeta> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let raw: WalkToml = toml::from_str(&text).map_err(|e| Error::parse(path, None, None, e.to_string().trim_end()))?;
    if raw.format != WALK_FORMAT {
        return Err(Error::parse(
            path,
            None,
            Some("format"),
            format!("expected \"{WALK_FORMAT}\", found \"{}\"", raw.format),
        ));
    }
    let camera = PinholeCamera {
        width: raw.camera.width,
        height: raw.camera.height,
        fx: raw.camera.fx,
        fy: raw.camera.fy,
        cx: raw.camera.cx,
        cy: raw.camera.cy,
    };
    camera.validate().map_err(|(key, message)| Error::parse(path, None, Some(&format!("camera.{key}")), message))?;
    let base_from_camera = raw
        .camera
        .base_from_camera
        .to_pose()
        .map_err(|m| Error::parse(path, None, Some("camera.base_from_camera"), m))?;
    let base_from_footprint = raw
        .robot
        .base_from_footprint
        .to_pose()
        .map_err(|m| Error::parse(path, None, Some("robot.base_from_footprint"), m))?;
    let width = raw.robot.footprint_width_m;
    if !(width.is_finite() && width > 0.0) {
        return Err(Error::parse(
            path,
            None,
            Some("robot.footprint_width_m"),
            format!("must be a positive number of metres, found {width}"),
        ));
    }
    Ok(WalkMeta { name: raw.name, camera, base_from_camera, base_from_footprint, footprint_width_m: width })
}

fn read_frames(path: &Path) -> Result<Vec<Frame>> {
    let file = fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = csv::ReaderBuilder::new().has_headers(true).from_reader(file);
    let csv_error = |e: csv::Error| {
        let line = e.position().map(csv::Position::line);
        Error::parse(path, line, None, e.to_string())
    };
    let header = reader.headers().map_err(csv_error)?.clone();
    let found: Vec<&str> = header.iter().collect();
    if found != FRAMES_HEADER && found != FRAMES_HEADER[..13] {
        return Err(Error::parse(
            path,
            Some(1),
            None,
            format!(
                "expected the header `{}` (the last column may be left out), found `{}`",
                FRAMES_HEADER.join(","),
                found.join(",")
            ),
        ));
    }
    let mut frames: Vec<Frame> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(csv_error)?;
        let line = record.position().map_or(0, csv::Position::line);
        let frame = parse_frame(path, line, &record)?;
        if let Some(previous) = frames.last() {
            if frame.index <= previous.index {
                return Err(Error::parse(
                    path,
                    Some(line),
                    Some("index"),
                    format!("indices must increase, found {} after {}", frame.index, previous.index),
                ));
            }
            if frame.timestamp_s < previous.timestamp_s {
                return Err(Error::parse(
                    path,
                    Some(line),
                    Some("timestamp_s"),
                    format!(
                        "timestamps must not go backwards, found {} after {}",
                        frame.timestamp_s, previous.timestamp_s
                    ),
                ));
            }
        }
        frames.push(frame);
    }
    Ok(frames)
}

fn parse_frame(path: &Path, line: u64, record: &csv::StringRecord) -> Result<Frame> {
    let field = |column: usize| record.get(column).unwrap_or("").trim();
    let fail = |column: usize, message: String| Error::parse(path, Some(line), Some(FRAMES_HEADER[column]), message);
    let number = |column: usize| -> Result<f64> {
        let text = field(column);
        let value: f64 = text.parse().map_err(|_| fail(column, format!("expected a number, found `{text}`")))?;
        if value.is_finite() {
            Ok(value)
        } else {
            Err(fail(column, format!("expected a finite number, found `{text}`")))
        }
    };
    let index = field(0)
        .parse::<u64>()
        .map_err(|_| fail(0, format!("expected a non-negative integer, found `{}`", field(0))))?;
    let timestamp_s = number(1)?;
    let split = match field(2) {
        "train" => Split::Train,
        "test" => Split::Test,
        "probe" => Split::Probe,
        other => return Err(fail(2, format!("expected `train`, `test` or `probe`, found `{other}`"))),
    };
    let scene = field(3).to_owned();
    let image = field(4);
    if image.is_empty() {
        return Err(fail(4, "expected an image path, found nothing".into()));
    }
    let mask = Some(field(5)).filter(|m| !m.is_empty()).map(PathBuf::from);
    let translation = [number(6)?, number(7)?, number(8)?];
    let rotation = [number(9)?, number(10)?, number(11)?, number(12)?];
    let world_from_base = pose_from_parts(translation, rotation).map_err(|m| fail(12, m))?;
    let novel = Some(field(13)).filter(|m| !m.is_empty()).map(PathBuf::from);
    Ok(Frame { index, timestamp_s, split, scene, image: PathBuf::from(image), mask, world_from_base, novel, line })
}

/// Writes a walk: `walk.toml` at creation, then frames one by one.
#[derive(Debug)]
pub struct WalkWriter {
    root: PathBuf,
    frames: csv::Writer<fs::File>,
    next_index: u64,
}

/// A frame to write; its image and mask paths are chosen by the writer.
#[derive(Debug, Clone)]
pub struct NewFrame<'a> {
    pub timestamp_s: f64,
    pub split: Split,
    pub scene: &'a str,
    pub world_from_base: Pose,
    pub image: &'a RgbImage,
    pub mask: Option<&'a Mask>,
    /// The pixels no train frame shows (probe frames), row-major.
    pub novel: Option<&'a [bool]>,
    /// Write the image as JPEG at this quality (1–100) instead of PNG.
    pub jpeg_quality: Option<u8>,
}

impl WalkWriter {
    /// Creates the walk folder (which may exist but must not hold a walk) and `walk.toml`.
    pub fn create(root: &Path, meta: &WalkMeta) -> Result<Self> {
        for dir in [root.to_owned(), root.join("images"), root.join("masks")] {
            fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
        let toml_path = root.join("walk.toml");
        let raw = WalkToml {
            format: WALK_FORMAT.to_owned(),
            name: meta.name.clone(),
            camera: CameraToml {
                width: meta.camera.width,
                height: meta.camera.height,
                fx: meta.camera.fx,
                fy: meta.camera.fy,
                cx: meta.camera.cx,
                cy: meta.camera.cy,
                base_from_camera: PoseToml::from(&meta.base_from_camera),
            },
            robot: RobotToml {
                base_from_footprint: PoseToml::from(&meta.base_from_footprint),
                footprint_width_m: meta.footprint_width_m,
            },
        };
        let text = toml::to_string(&raw).map_err(|e| Error::InvalidInput(format!("cannot write walk.toml: {e}")))?;
        fs::write(&toml_path, text).map_err(|e| Error::io(&toml_path, e))?;
        let csv_path = root.join("frames.csv");
        let file = fs::File::create(&csv_path).map_err(|e| Error::io(&csv_path, e))?;
        let mut frames = csv::Writer::from_writer(file);
        frames.write_record(FRAMES_HEADER).map_err(|e| Error::io(&csv_path, std::io::Error::other(e)))?;
        Ok(Self { root: root.to_owned(), frames, next_index: 0 })
    }

    /// Writes one frame's image (PNG, or JPEG when asked), mask (PNG) and row.
    pub fn write(&mut self, frame: &NewFrame<'_>) -> Result<()> {
        let index = self.next_index;
        let image_rel = match frame.jpeg_quality {
            Some(_) => format!("images/{index:06}.jpg"),
            None => format!("images/{index:06}.png"),
        };
        let image_path = self.root.join(&image_rel);
        let written = match frame.jpeg_quality {
            Some(quality) => fs::File::create(&image_path).map_err(|e| Error::io(&image_path, e)).and_then(|file| {
                let mut encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(
                    std::io::BufWriter::new(file),
                    quality.clamp(1, 100),
                );
                encoder
                    .encode_image(frame.image)
                    .map_err(|e| Error::parse(&image_path, None, None, format!("cannot write image: {e}")))
            }),
            None => frame
                .image
                .save(&image_path)
                .map_err(|e| Error::parse(&image_path, None, None, format!("cannot write image: {e}"))),
        };
        written?;
        let mask_rel = match frame.mask {
            Some(mask) => {
                let rel = format!("masks/{index:06}.png");
                mask.write_png(&self.root.join(&rel))?;
                rel
            }
            None => String::new(),
        };
        let novel_rel = match frame.novel {
            Some(novel) => {
                let rel = format!("novel/{index:06}.png");
                let dir = self.root.join("novel");
                fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                let path = self.root.join(&rel);
                let (width, height) = frame.image.dimensions();
                let bytes = novel.iter().map(|&n| if n { 255 } else { 0 }).collect();
                let gray = image::GrayImage::from_raw(width, height, bytes).ok_or_else(|| {
                    Error::InvalidInput(format!("frame {index}: the novel mask is not {width}×{height}"))
                })?;
                gray.save(&path)
                    .map_err(|e| Error::parse(&path, None, None, format!("cannot write novel mask: {e}")))?;
                rel
            }
            None => String::new(),
        };
        let t = frame.world_from_base.translation.vector;
        let q = rotation_xyzw(&frame.world_from_base);
        let csv_path = self.root.join("frames.csv");
        // `{:?}` prints the shortest string that reads back to the same f64.
        let row = [
            index.to_string(),
            format!("{:?}", frame.timestamp_s),
            frame.split.as_str().to_owned(),
            frame.scene.to_owned(),
            image_rel,
            mask_rel,
            format!("{:?}", t.x),
            format!("{:?}", t.y),
            format!("{:?}", t.z),
            format!("{:?}", q[0]),
            format!("{:?}", q[1]),
            format!("{:?}", q[2]),
            format!("{:?}", q[3]),
            novel_rel,
        ];
        self.frames.write_record(&row).map_err(|e| Error::io(&csv_path, std::io::Error::other(e)))?;
        self.next_index += 1;
        Ok(())
    }

    /// Flushes `frames.csv`.
    pub fn finish(mut self) -> Result<()> {
        let csv_path = self.root.join("frames.csv");
        self.frames.flush().map_err(|e| Error::io(&csv_path, e))?;
        let file = self.frames.into_inner().map_err(|e| Error::io(&csv_path, std::io::Error::other(e.to_string())))?;
        let mut file = file;
        file.flush().map_err(|e| Error::io(&csv_path, e))?;
        file.sync_all().map_err(|e| Error::io(&csv_path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mask::Label;

    fn meta() -> WalkMeta {
        WalkMeta {
            name: "tiny".into(),
            camera: PinholeCamera { width: 4, height: 3, fx: 3.0, fy: 3.0, cx: 2.0, cy: 1.5 },
            base_from_camera: pose_from_parts([0.35, 0.0, 0.15], [-0.5, 0.5, -0.5, 0.5]).unwrap(),
            base_from_footprint: pose_from_parts([0.0, 0.0, -0.45], [0.0, 0.0, 0.0, 1.0]).unwrap(),
            footprint_width_m: 0.3,
        }
    }

    fn write_tiny(root: &Path) {
        let mut writer = WalkWriter::create(root, &meta()).unwrap();
        let image = RgbImage::from_pixel(4, 3, image::Rgb([10, 20, 30]));
        let mask = Mask::filled(4, 3, Label::Traversable);
        let novel: Vec<bool> = (0..12).map(|i| i % 5 == 0).collect();
        for k in 0..4 {
            writer
                .write(&NewFrame {
                    timestamp_s: 0.1 * k as f64,
                    split: [Split::Train, Split::Train, Split::Test, Split::Probe][k],
                    scene: "a",
                    world_from_base: pose_from_parts([k as f64 * 0.3, 0.1, 0.45], [0.0, 0.0, 0.6, 0.8]).unwrap(),
                    image: &image,
                    mask: (k >= 2).then_some(&mask),
                    novel: (k == 3).then_some(&novel[..]),
                    jpeg_quality: (k == 1).then_some(90),
                })
                .unwrap();
        }
        writer.finish().unwrap();
    }

    #[test]
    fn written_walk_reads_back_exactly() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny(dir.path());
        let walk = Walk::open(dir.path()).unwrap();
        assert_eq!(walk.meta, meta());
        assert_eq!(walk.frames.len(), 4);
        assert_eq!(walk.train_frames().count(), 2);
        let probe: Vec<&Frame> = walk.probe_frames().collect();
        assert_eq!((probe.len(), walk.test_frames().count()), (1, 1));
        let novel = walk.load_novel(probe[0]).unwrap().unwrap();
        assert_eq!(novel.iter().filter(|n| **n).count(), 3);
        assert!(novel[0] && novel[5] && novel[10] && !novel[1]);
        assert_eq!(walk.load_novel(&walk.frames[2]).unwrap(), None);
        let test = walk.test_frames().next().unwrap();
        assert_eq!(test.line, 4);
        assert_eq!(test.world_from_base.translation.vector.x, 0.6);
        assert_eq!(walk.load_mask(test).unwrap().unwrap().count(Label::Traversable), 12);
        assert_eq!(walk.load_image(test).unwrap().get_pixel(3, 2).0, [10, 20, 30]);
        // Frame 1 was written as JPEG: lossy, but close and of the right size.
        assert_eq!(walk.frames[1].image, PathBuf::from("images/000001.jpg"));
        let jpeg = walk.load_image(&walk.frames[1]).unwrap();
        assert!(jpeg.pixels().all(|p| p.0.iter().zip([10u8, 20, 30]).all(|(a, b)| a.abs_diff(b) <= 8)));
    }

    fn rewrite_line(root: &Path, line: usize, f: impl Fn(&str) -> String) {
        let path = root.join("frames.csv");
        let text = fs::read_to_string(&path).unwrap();
        let lines: Vec<String> =
            text.lines().enumerate().map(|(i, l)| if i + 1 == line { f(l) } else { l.to_owned() }).collect();
        fs::write(&path, lines.join("\n") + "\n").unwrap();
    }

    fn open_error(root: &Path) -> String {
        Walk::open(root).unwrap_err().to_string()
    }

    #[test]
    fn nan_and_non_unit_quaternions_name_file_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny(dir.path());
        rewrite_line(dir.path(), 3, |l| l.replacen("0.8", "NaN", 1));
        let message = open_error(dir.path());
        assert!(message.contains("frames.csv line 3, column `qw`"), "{message}");
        assert!(message.contains("finite"), "{message}");

        write_tiny(dir.path());
        rewrite_line(dir.path(), 2, |l| l.replacen("0.8", "0.9", 1));
        let message = open_error(dir.path());
        assert!(message.contains("line 2, column `qw`") && message.contains("unit norm"), "{message}");
    }

    #[test]
    fn malformed_rows_are_reported_not_panicked_on() {
        let dir = tempfile::tempdir().unwrap();
        type Edit<'a> = &'a dyn Fn(&str) -> String;
        let cases: [(usize, Edit, &str); 5] = [
            (1, &|_| "index,time,split".into(), "line 1: expected the header"),
            (2, &|l| l.replacen("train", "walk", 1), "line 2, column `split`"),
            (2, &|l| l.replacen(",0.1,", ",x,", 1), "column `ty`: expected a number"),
            (3, &|l| l.split(',').take(5).collect::<Vec<_>>().join(","), "line 3"),
            (3, &|l| l.replacen("0.1", "-5", 1), "line 3, column `timestamp_s`: timestamps must not go backwards"),
        ];
        for (line, edit, expected) in cases {
            write_tiny(dir.path());
            rewrite_line(dir.path(), line, edit);
            let message = open_error(dir.path());
            assert!(message.contains(expected), "expected `{expected}` in `{message}`");
        }
    }

    #[test]
    fn walks_without_the_novel_column_still_read_and_bad_novel_masks_are_named() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny(dir.path());
        // A walk written before the `novel` column: thirteen columns, no probe frames.
        let path = dir.path().join("frames.csv");
        let text = fs::read_to_string(&path).unwrap();
        let legacy: Vec<String> =
            text.lines().take(4).map(|l| l.rsplit_once(',').map_or(l, |(kept, _)| kept).to_owned()).collect();
        fs::write(&path, legacy.join("\n") + "\n").unwrap();
        let walk = Walk::open(dir.path()).unwrap();
        assert_eq!((walk.frames.len(), walk.probe_frames().count()), (3, 0));
        assert!(walk.frames.iter().all(|f| f.novel.is_none()));

        write_tiny(dir.path());
        let walk = Walk::open(dir.path()).unwrap();
        image::GrayImage::from_pixel(4, 3, image::Luma([7])).save(dir.path().join("novel/000003.png")).unwrap();
        let message = walk.load_novel(&walk.frames[3]).unwrap_err().to_string();
        assert!(message.contains("000003.png") && message.contains("0 and 255 only, found 7"), "{message}");
    }

    #[test]
    fn corrupt_and_missized_images_name_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny(dir.path());
        let walk = Walk::open(dir.path()).unwrap();
        fs::write(dir.path().join("images/000001.jpg"), b"\xff\xd8\xff broken").unwrap();
        let message = walk.load_image(&walk.frames[1]).unwrap_err().to_string();
        assert!(message.contains("000001.jpg") && message.contains("frames.csv line 3"), "{message}");
        RgbImage::new(5, 3).save(dir.path().join("images/000000.png")).unwrap();
        let message = walk.load_image(&walk.frames[0]).unwrap_err().to_string();
        assert!(message.contains("is 5×3, but walk.toml's camera is 4×3"), "{message}");
        fs::remove_file(dir.path().join("masks/000002.png")).unwrap();
        let message = walk.load_mask(&walk.frames[2]).unwrap_err().to_string();
        assert!(message.contains("000002.png") && message.contains("line 4"), "{message}");
    }

    #[test]
    fn bad_walk_toml_names_the_key() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny(dir.path());
        let path = dir.path().join("walk.toml");
        let original = fs::read_to_string(&path).unwrap();
        fs::write(&path, original.replace("imost-walk/1", "imost-walk/9")).unwrap();
        assert!(open_error(dir.path()).contains("column `format`"));
        fs::write(&path, original.replace("fx = 3.0", "fx = -3.0")).unwrap();
        assert!(open_error(dir.path()).contains("`camera.fx`"));
        fs::write(&path, original.replace("fx = 3.0", "fxx = 3.0")).unwrap();
        assert!(open_error(dir.path()).contains("unknown field `fxx`"));
    }
}

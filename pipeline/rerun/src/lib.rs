//! The online loop's visual log as a rerun recording (`imost run --rerun file.rrd`, then
//! `rerun file.rrd`): [`RerunLog`] is a [`StreamLog`] that writes, on the timelines
//! `frame` (the train frame's place in the stream) and `stamp` (its time in the walk):
//!
//! - per train frame, at the working size: `camera/image`, `camera/traversability` (the
//!   prediction before the frame is learnt from), `camera/annotation` (the annotator's
//!   mask, a segmentation image), `camera/footprints` (the projected footprints),
//!   `memory/cluster` (the cluster of the frame's node), `memory/nodes` and
//!   `learner/loss` with one `learner/loss/<term>` per loss term; `stream/scene` on
//!   each change of scene;
//! - after each stage and at the end, for every test frame at the input's size:
//!   `test/<scene>/<frame>/traversability`, over its `image` and `truth` (logged once,
//!   static), so the viewer draws the test set's overlays at each stage.
//!
//! The entity paths are those the Python example (`python/examples/replay_mcap.py
//! --rerun`) writes for the live session.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use imost_core::{Error, Label, Mask, Result, RgbImage, ScoreMap};
use imost_pipeline::visual_log::{LearntFrame, StreamLog, TestPrediction};
use rerun::{
    AnnotationContext, ChannelDatatype, ColorModel, Image, ImageFormat, Points2D, RecordingStream,
    RecordingStreamBuilder, Rgba32, Scalars, SegmentationImage, TextLog,
};

/// The application id rerun's viewer groups the recordings under.
pub const APPLICATION_ID: &str = "imost";

/// A rerun recording written to a `.rrd` file as the loop goes.
pub struct RerunLog {
    stream: RecordingStream,
    path: PathBuf,
    /// Test frames whose image and ground truth are logged.
    test_frames: HashSet<(String, u64)>,
    scene: Option<String>,
}

impl std::fmt::Debug for RerunLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RerunLog").field("path", &self.path).finish_non_exhaustive()
    }
}

impl RerunLog {
    /// A new recording into `path` (created or truncated), its mask classes named.
    pub fn create(path: &Path) -> Result<Self> {
        let stream = RecordingStreamBuilder::new(APPLICATION_ID).save(path).map_err(|e| failed(path, &e))?;
        let log = Self { stream, path: path.to_owned(), test_frames: HashSet::new(), scene: None };
        // The annotation's and ground truth's classes: their names, and unknown see-through.
        let classes = AnnotationContext::new([
            (Label::NotTraversable as u16, "not traversable", Rgba32::from_rgb(220, 50, 40)),
            (Label::Traversable as u16, "traversable", Rgba32::from_rgb(40, 200, 70)),
            (Label::Unknown as u16, "unknown", Rgba32::from_unmultiplied_rgba(0, 0, 0, 0)),
        ]);
        log.stream.log_static("/", &classes).map_err(|e| failed(path, &e))?;
        Ok(log)
    }

    fn at(&self, sequence: u64, stamp_s: f64) {
        self.stream.set_time_sequence("frame", i64::try_from(sequence).unwrap_or(i64::MAX));
        self.stream.set_duration_secs("stamp", stamp_s);
    }

    fn log(&self, entity: &str, what: &impl rerun::AsComponents) -> Result<()> {
        self.stream.log(entity, what).map_err(|e| failed(&self.path, &e))
    }
}

impl StreamLog for RerunLog {
    fn learnt(&mut self, frame: &LearntFrame<'_>) -> Result<()> {
        self.at(frame.sequence, frame.stamp_s);
        if self.scene.as_deref() != Some(frame.scene) {
            self.log("stream/scene", &TextLog::new(frame.scene))?;
            self.scene = Some(frame.scene.to_owned());
        }
        self.log("camera/image", &rgb(frame.image))?;
        self.log("camera/traversability", &scores(frame.prediction))?;
        self.log("camera/annotation", &segmentation(frame.annotation).with_opacity(0.5))?;
        let footprints: Vec<(f32, f32)> = frame.footprints.iter().map(|&(x, y)| (x as f32, y as f32)).collect();
        self.log("camera/footprints", &Points2D::new(footprints).with_radii([1.5]))?;
        if let Some(cluster) = frame.cluster {
            self.log("memory/cluster", &Scalars::single(cluster as f64))?;
        }
        self.log("memory/nodes", &Scalars::single(frame.memory_nodes as f64))?;
        if let Some(loss) = &frame.loss {
            self.log("learner/loss", &Scalars::single(f64::from(loss.total)))?;
            for (term, value) in &loss.terms {
                self.log(&format!("learner/loss/{term}"), &Scalars::single(f64::from(*value)))?;
            }
        }
        Ok(())
    }

    fn test_prediction(&mut self, prediction: &TestPrediction<'_>) -> Result<()> {
        let base = format!("test/{}/{:06}", path_part(prediction.scene), prediction.id);
        if self.test_frames.insert((prediction.scene.to_owned(), prediction.id)) {
            let static_log = |entity: String, what: &dyn rerun::AsComponents| {
                self.stream.log_static(entity, what).map_err(|e| failed(&self.path, &e))
            };
            static_log(format!("{base}/image"), &rgb(prediction.image))?;
            static_log(format!("{base}/truth"), &segmentation(prediction.truth).with_opacity(0.3))?;
        }
        self.at(prediction.after, prediction.after_stamp_s);
        self.log(&format!("{base}/traversability"), &scores(prediction.prediction).with_opacity(0.6))
    }

    fn finish(&mut self) -> Result<()> {
        self.stream.flush_blocking().map_err(|e| failed(&self.path, &e))
    }
}

fn failed(path: &Path, error: &dyn std::fmt::Display) -> Error {
    Error::InvalidInput(format!("cannot write the visual log {}: {error}", path.display()))
}

fn rgb(image: &RgbImage) -> Image {
    Image::from_rgb24(image.as_raw().clone(), [image.width(), image.height()])
}

/// A map of scores in [0, 1] as a one-channel float image.
fn scores(map: &ScoreMap) -> Image {
    let size = [u32::try_from(map.width()).unwrap_or(u32::MAX), u32::try_from(map.height()).unwrap_or(u32::MAX)];
    Image::from_elements(map.values(), size, ColorModel::L)
}

/// A mask as class ids (the [`Label`] values the annotation context names).
fn segmentation(mask: &Mask) -> SegmentationImage {
    let ids: Vec<u8> = mask.labels().iter().map(|l| *l as u8).collect();
    let size = [u32::try_from(mask.width()).unwrap_or(u32::MAX), u32::try_from(mask.height()).unwrap_or(u32::MAX)];
    SegmentationImage::new(ids, ImageFormat::segmentation(size, ChannelDatatype::U8))
}

/// `name` as one part of an entity path: letters, digits, `-` and `_` kept, the rest `_`.
fn path_part(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

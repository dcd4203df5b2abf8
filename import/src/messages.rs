//! The ROS messages an import reads, decoded from either wire format: sensor_msgs
//! Image, CompressedImage and CameraInfo; nav_msgs/Odometry; geometry_msgs PoseStamped
//! and PoseWithCovarianceStamped; tf2_msgs/TFMessage. Only the fields an import uses are
//! kept; the rest of each message is not read.

use crate::wire::{Encoding, WireReader, WireResult, WireWriter};

/// A message type name without ROS2's `/msg/` (`sensor_msgs/msg/Image` → `sensor_msgs/Image`).
pub fn canonical_type(name: &str) -> String {
    name.replacen("/msg/", "/", 1)
}

/// `std_msgs/Header`: the stamp in nanoseconds since the epoch and the frame.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    pub stamp_ns: i64,
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut WireReader<'_>) -> WireResult<Self> {
        let (secs, nsecs) = match r.encoding() {
            Encoding::Ros1 => {
                r.u32("header.seq")?;
                (i64::from(r.u32("header.stamp.secs")?), r.u32("header.stamp.nsecs")?)
            }
            Encoding::Cdr => (i64::from(r.i32("header.stamp.sec")?), r.u32("header.stamp.nanosec")?),
        };
        Ok(Self { stamp_ns: secs * 1_000_000_000 + i64::from(nsecs), frame_id: r.string("header.frame_id")? })
    }

    fn write(&self, w: &mut WireWriter) {
        let (secs, nsecs) = (self.stamp_ns.div_euclid(1_000_000_000), self.stamp_ns.rem_euclid(1_000_000_000));
        match w.encoding() {
            Encoding::Ros1 => {
                w.u32(0);
                w.u32(secs as u32);
            }
            Encoding::Cdr => w.i32(secs as i32),
        }
        w.u32(nsecs as u32);
        w.string(&self.frame_id);
    }
}

/// `sensor_msgs/Image`, its pixels borrowed from the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RawImage<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

impl<'a> RawImage<'a> {
    pub fn read(r: &mut WireReader<'a>) -> WireResult<Self> {
        Ok(Self {
            header: Header::read(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")? != 0,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }

    pub fn write(&self, w: &mut WireWriter) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(u8::from(self.is_bigendian));
        w.u32(self.step);
        w.bytes(self.data);
    }
}

/// `sensor_msgs/CompressedImage` (JPEG or PNG).
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImage<'a> {
    pub header: Header,
    pub format: String,
    pub data: &'a [u8],
}

impl<'a> CompressedImage<'a> {
    pub fn read(r: &mut WireReader<'a>) -> WireResult<Self> {
        Ok(Self { header: Header::read(r)?, format: r.string("format")?, data: r.bytes("data")? })
    }

    pub fn write(&self, w: &mut WireWriter) {
        self.header.write(w);
        w.string(&self.format);
        w.bytes(self.data);
    }
}

/// `sensor_msgs/CameraInfo`: the calibration's size, model and matrices.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
}

impl CameraInfo {
    pub fn read(r: &mut WireReader<'_>) -> WireResult<Self> {
        Ok(Self {
            header: Header::read(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_sequence("D")?,
            k: r.f64_array("K")?,
            r: r.f64_array("R")?,
            p: r.f64_array("P")?,
        })
    }

    pub fn write(&self, w: &mut WireWriter) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_sequence(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        // binning_x, binning_y, roi (x, y, height, width, do_rectify).
        for _ in 0..6 {
            w.u32(0);
        }
        w.u8(0);
    }
}

/// A stamped rigid transform `parent_from_child`, however it was sent: Odometry,
/// PoseStamped, PoseWithCovarianceStamped or one entry of a TFMessage. `child` is empty
/// where the message does not name it (PoseStamped).
#[derive(Debug, Clone, PartialEq)]
pub struct StampedTransform {
    pub header: Header,
    pub child: String,
    pub translation: [f64; 3],
    /// `[x, y, z, w]`, as sent (not yet checked for unit norm).
    pub rotation_xyzw: [f64; 4],
}

impl StampedTransform {
    fn read_pose(r: &mut WireReader<'_>, header: Header, child: String) -> WireResult<Self> {
        Ok(Self { header, child, translation: r.f64_array("position")?, rotation_xyzw: r.f64_array("orientation")? })
    }

    /// `nav_msgs/Odometry`: `header.frame_id` from `child_frame_id`.
    pub fn read_odometry(r: &mut WireReader<'_>) -> WireResult<Self> {
        let header = Header::read(r)?;
        let child = r.string("child_frame_id")?;
        Self::read_pose(r, header, child)
    }

    /// `geometry_msgs/PoseStamped` and `PoseWithCovarianceStamped` (the covariance follows
    /// the pose and is not read).
    pub fn read_pose_stamped(r: &mut WireReader<'_>) -> WireResult<Self> {
        let header = Header::read(r)?;
        Self::read_pose(r, header, String::new())
    }

    /// `tf2_msgs/TFMessage`: every `geometry_msgs/TransformStamped` in it.
    pub fn read_tf(r: &mut WireReader<'_>) -> WireResult<Vec<Self>> {
        let n = r.count("transforms", 4 + 8 + 4 + 4 + 56)?;
        (0..n)
            .map(|_| {
                let header = Header::read(r)?;
                let child = r.string("child_frame_id")?;
                Ok(Self {
                    header,
                    child,
                    translation: r.f64_array("transform.translation")?,
                    rotation_xyzw: r.f64_array("transform.rotation")?,
                })
            })
            .collect()
    }

    pub fn write_odometry(&self, w: &mut WireWriter) {
        self.header.write(w);
        w.string(&self.child);
        self.write_pose(w);
        // Pose covariance, then the twist and its covariance.
        w.f64_array(&[0.0; 36 + 6 + 36]);
    }

    pub fn write_pose_stamped(&self, w: &mut WireWriter) {
        self.header.write(w);
        self.write_pose(w);
    }

    pub fn write_tf(transforms: &[Self], w: &mut WireWriter) {
        w.u32(transforms.len() as u32);
        for t in transforms {
            t.header.write(w);
            w.string(&t.child);
            t.write_pose(w);
        }
    }

    fn write_pose(&self, w: &mut WireWriter) {
        w.f64_array(&self.translation);
        w.f64_array(&self.rotation_xyzw);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header { stamp_ns: 1_700_000_000_123_456_789, frame_id: "cam".into() }
    }

    #[test]
    fn every_message_round_trips_in_both_encodings() {
        for encoding in [Encoding::Ros1, Encoding::Cdr] {
            let pixels = [1u8, 2, 3, 4, 5, 6];
            let image = RawImage {
                header: header(),
                height: 1,
                width: 2,
                encoding: "rgb8".into(),
                is_bigendian: false,
                step: 6,
                data: &pixels,
            };
            let mut w = WireWriter::new(encoding);
            image.write(&mut w);
            let bytes = w.finish();
            assert_eq!(RawImage::read(&mut WireReader::new(encoding, &bytes).unwrap()).unwrap(), image);

            let info = CameraInfo {
                header: header(),
                height: 3,
                width: 4,
                distortion_model: "plumb_bob".into(),
                d: vec![-0.3, 0.1, 0.0, 0.0, 0.0],
                k: [500.0, 0.0, 2.0, 0.0, 500.0, 1.5, 0.0, 0.0, 1.0],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [500.0, 0.0, 2.0, 0.0, 0.0, 500.0, 1.5, 0.0, 0.0, 0.0, 1.0, 0.0],
            };
            let mut w = WireWriter::new(encoding);
            info.write(&mut w);
            let bytes = w.finish();
            assert_eq!(CameraInfo::read(&mut WireReader::new(encoding, &bytes).unwrap()).unwrap(), info);

            let pose = StampedTransform {
                header: header(),
                child: "base".into(),
                translation: [1.0, 2.0, 3.0],
                rotation_xyzw: [0.0, 0.0, 0.6, 0.8],
            };
            let mut w = WireWriter::new(encoding);
            pose.write_odometry(&mut w);
            let bytes = w.finish();
            assert_eq!(StampedTransform::read_odometry(&mut WireReader::new(encoding, &bytes).unwrap()).unwrap(), pose);
            let mut w = WireWriter::new(encoding);
            StampedTransform::write_tf(&[pose.clone(), pose.clone()], &mut w);
            let bytes = w.finish();
            let tf = StampedTransform::read_tf(&mut WireReader::new(encoding, &bytes).unwrap()).unwrap();
            assert_eq!(tf, vec![pose.clone(), pose.clone()]);
        }
        assert_eq!(canonical_type("sensor_msgs/msg/Image"), "sensor_msgs/Image");
    }
}

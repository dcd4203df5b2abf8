//! Fuzzes the ROS message decoders in both wire formats, and the image decoders on what
//! they return: any bytes must decode or fail with an error.
#![no_main]

use imost_import::messages::{CameraInfo, CompressedImage, RawImage, StampedTransform};
use imost_import::wire::{Encoding, WireReader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for encoding in [Encoding::Ros1, Encoding::Cdr] {
        let reader = || WireReader::new(encoding, data);
        if let Ok(mut r) = reader() {
            if let Ok(image) = RawImage::read(&mut r) {
                // Refuse absurd sizes before allocating, as the importer's memory would.
                if u64::from(image.width) * u64::from(image.height) <= 1 << 22 {
                    let _ = imost_import::pixels::decode_raw(&image);
                }
            }
        }
        if let Ok(mut r) = reader() {
            if let Ok(image) = CompressedImage::read(&mut r) {
                let _ = imost_import::pixels::decode_compressed(&image);
            }
        }
        if let Ok(mut r) = reader() {
            if let Ok(info) = CameraInfo::read(&mut r) {
                let _ = imost_import::calibration::Calibration::from_camera_info(&info);
            }
        }
        for read in [StampedTransform::read_odometry, StampedTransform::read_pose_stamped] {
            if let Ok(mut r) = reader() {
                let _ = read(&mut r);
            }
        }
        if let Ok(mut r) = reader() {
            let _ = StampedTransform::read_tf(&mut r);
        }
    }
});

//! A `sensor_msgs/msg/Image`'s pixels in the frame format's terms: depth
//! (`16UC1`/`mono16` as they are, `32FC1` metres into depth units) and the
//! FO image (`rgb8`, packed as the folder's PNG).

use super::super::{Camera, FoPixel, FrameError};
use super::messages::Image;

/// The depth encodings read.
pub const DEPTH_ENCODINGS: [&str; 3] = ["16UC1", "mono16", "32FC1"];
/// The FO image's encoding.
pub const FO_ENCODING: &str = "rgb8";

// Each row's `width * bytes` pixel bytes, after checking the image's shape.
fn rows<'a>(
    image: &'a Image<'_>,
    camera: &Camera,
    bytes: usize,
    what: &str,
) -> Result<impl Iterator<Item = &'a [u8]>, FrameError> {
    let bad = |why: String| FrameError::Invalid(format!("{what}: {why}"));
    if (image.width, image.height) != (camera.width, camera.height) {
        return Err(bad(format!(
            "{}×{} pixels, the camera info says {}×{}",
            image.width, image.height, camera.width, camera.height
        )));
    }
    let row = image.width as usize * bytes;
    let step = image.step as usize;
    if step < row || image.data.len() < step * image.height as usize {
        return Err(bad(format!(
            "{} bytes with a step of {step}, too few for {}×{} of {bytes}-byte pixels",
            image.data.len(),
            image.width,
            image.height
        )));
    }
    Ok(image
        .data
        .chunks_exact(step)
        .take(image.height as usize)
        .map(move |r| &r[..row]))
}

/// The depth image in depth units of `camera.depth_scale` metres (0: no
/// reading; a `32FC1` value that is not finite, not positive or beyond the
/// 16-bit range is none).
pub fn depth(image: &Image<'_>, camera: &Camera, what: &str) -> Result<Vec<u16>, FrameError> {
    let big = image.is_bigendian != 0;
    let mut out = Vec::with_capacity(camera.pixels());
    match image.encoding.as_str() {
        "16UC1" | "mono16" => {
            for r in rows(image, camera, 2, what)? {
                out.extend(r.chunks_exact(2).map(|b| {
                    let b = [b[0], b[1]];
                    if big {
                        u16::from_be_bytes(b)
                    } else {
                        u16::from_le_bytes(b)
                    }
                }));
            }
        }
        "32FC1" => {
            for r in rows(image, camera, 4, what)? {
                out.extend(r.chunks_exact(4).map(|b| {
                    let b = [b[0], b[1], b[2], b[3]];
                    let m = if big {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    let units = (m / camera.depth_scale).round();
                    if units.is_finite() && units >= 1.0 && units <= f32::from(u16::MAX) {
                        units as u16
                    } else {
                        0
                    }
                }));
            }
        }
        e => return Err(encoding_error(what, e, &DEPTH_ENCODINGS.join(", "))),
    }
    Ok(out)
}

/// The FO image's pixels.
pub fn fo(image: &Image<'_>, camera: &Camera, what: &str) -> Result<Vec<FoPixel>, FrameError> {
    if image.encoding != FO_ENCODING {
        return Err(encoding_error(what, &image.encoding, FO_ENCODING));
    }
    let mut out = Vec::with_capacity(camera.pixels());
    for r in rows(image, camera, 3, what)? {
        out.extend(r.chunks_exact(3).map(|p| FoPixel {
            label: u16::from_be_bytes([p[0], p[1]]),
            instance: p[2],
        }));
    }
    Ok(out)
}

/// The error of an image in an encoding that is not read.
pub fn encoding_error(what: &str, found: &str, want: &str) -> FrameError {
    FrameError::Invalid(format!(
        "{what}: image encoding {found:?}, expected {want} (README \"With ROS 2 and Foxglove\")"
    ))
}

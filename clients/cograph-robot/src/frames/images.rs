//! The per-frame images: the 16-bit depth PNG, the FO image (the paper's
//! feature-object image: a 24-bit PNG whose pixel holds a 16-bit label index
//! in red and green, high byte first, and an 8-bit instance index in blue, 0
//! for none), and the per-instance features (little-endian f32, one row per
//! instance index, row 0 unused).

use std::io::{BufReader, Cursor};

use super::FrameError;

/// A pixel of the FO image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct FoPixel {
    /// Index into the team's label vocabulary.
    pub label: u16,
    /// Instance index within the frame; 0: no object.
    pub instance: u8,
}

fn decode(
    bytes: &[u8],
    what: &str,
) -> Result<(u32, u32, png::ColorType, png::BitDepth, Vec<u8>), FrameError> {
    let bad = |e: png::DecodingError| FrameError::Invalid(format!("{what}: {e}"));
    let mut reader = png::Decoder::new(BufReader::new(Cursor::new(bytes)))
        .read_info()
        .map_err(bad)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| FrameError::Invalid(format!("{what}: image too large")))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(bad)?;
    buf.truncate(info.buffer_size());
    Ok((
        info.width,
        info.height,
        info.color_type,
        info.bit_depth,
        buf,
    ))
}

fn encode(
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(color);
    enc.set_depth(depth);
    // Fast compression: frames are written once and read once.
    enc.set_compression(png::Compression::Fast);
    // Writing into a Vec of the right shape cannot fail.
    let mut w = enc.write_header().expect("PNG header into memory");
    w.write_image_data(data).expect("PNG data into memory");
    drop(w);
    out
}

fn check_size(what: &str, w: u32, h: u32, want: (u32, u32)) -> Result<(), FrameError> {
    if (w, h) == want {
        Ok(())
    } else {
        Err(FrameError::Invalid(format!(
            "{what}: {w}×{h} pixels, camera.json says {}×{}",
            want.0, want.1
        )))
    }
}

/// Decodes a 16-bit grayscale depth PNG of `size` (width, height).
pub fn decode_depth(bytes: &[u8], size: (u32, u32)) -> Result<Vec<u16>, FrameError> {
    let (w, h, color, depth, buf) = decode(bytes, "depth image")?;
    check_size("depth image", w, h, size)?;
    if color != png::ColorType::Grayscale || depth != png::BitDepth::Sixteen {
        return Err(FrameError::Invalid(format!(
            "depth image: {color:?} {depth:?}, expected 16-bit grayscale"
        )));
    }
    Ok(buf
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect())
}

/// Encodes a 16-bit depth image.
pub fn encode_depth(width: u32, height: u32, depth: &[u16]) -> Vec<u8> {
    let data: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    encode(
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &data,
    )
}

/// Decodes an FO image of `size`.
pub fn decode_fo(bytes: &[u8], size: (u32, u32)) -> Result<Vec<FoPixel>, FrameError> {
    let (w, h, color, depth, buf) = decode(bytes, "FO image")?;
    check_size("FO image", w, h, size)?;
    if color != png::ColorType::Rgb || depth != png::BitDepth::Eight {
        return Err(FrameError::Invalid(format!(
            "FO image: {color:?} {depth:?}, expected 24-bit RGB"
        )));
    }
    Ok(buf
        .chunks_exact(3)
        .map(|p| FoPixel {
            label: u16::from_be_bytes([p[0], p[1]]),
            instance: p[2],
        })
        .collect())
}

/// Encodes an FO image.
pub fn encode_fo(width: u32, height: u32, fo: &[FoPixel]) -> Vec<u8> {
    let data: Vec<u8> = fo
        .iter()
        .flat_map(|p| {
            let [a, b] = p.label.to_be_bytes();
            [a, b, p.instance]
        })
        .collect();
    encode(
        width,
        height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &data,
    )
}

/// Decodes the features file: rows of `dim` floats.
pub fn decode_features(bytes: &[u8], dim: usize) -> Result<Vec<f32>, FrameError> {
    if dim == 0 || !bytes.len().is_multiple_of(4 * dim) {
        return Err(FrameError::Invalid(format!(
            "features: {} bytes is not a whole number of {dim}-float rows",
            bytes.len()
        )));
    }
    let v: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    check_finite(&v)?;
    Ok(v)
}

/// Refuses features with a value that is not finite (a folder's or a bag's).
pub fn check_finite(features: &[f32]) -> Result<(), FrameError> {
    if features.iter().any(|x| !x.is_finite()) {
        return Err(FrameError::Invalid(
            "features: a value is not finite".into(),
        ));
    }
    Ok(())
}

/// Encodes rows of features.
pub fn encode_features(rows: &[f32]) -> Vec<u8> {
    rows.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_round_trip_and_a_wrong_shape_is_refused() {
        let depth: Vec<u16> = (0..12).map(|i| i * 1000).collect();
        let png = encode_depth(4, 3, &depth);
        assert_eq!(decode_depth(&png, (4, 3)).unwrap(), depth);
        assert!(decode_depth(&png, (3, 4)).is_err());
        let fo: Vec<FoPixel> = (0..12u16)
            .map(|i| FoPixel {
                label: 300 + i,
                instance: (i % 3) as u8,
            })
            .collect();
        let png = encode_fo(4, 3, &fo);
        assert_eq!(decode_fo(&png, (4, 3)).unwrap(), fo);
        assert!(
            decode_depth(&png, (4, 3)).is_err(),
            "an FO image is not a depth image"
        );
        assert!(decode_fo(b"not a png", (4, 3)).is_err());
        let rows = [1.0f32, 2.0, 3.0, 4.0];
        assert_eq!(decode_features(&encode_features(&rows), 2).unwrap(), rows);
        assert!(decode_features(&encode_features(&rows), 3).is_err());
    }
}

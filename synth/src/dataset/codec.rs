//! Image and label codecs: PNG (fast, deterministic), JPEG and raw rgb8 frames; mono8 class
//! masks; granule-id masks as a 16-bit PNG of per-frame local indices plus an id table.

use std::io::Cursor;
use std::path::Path;

use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};

/// Most distinct granule ids one frame's id mask can hold (16-bit local indices).
pub const MAX_IDS_PER_FRAME: usize = 1 << 16;

/// How a frame image is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum ImageFormat {
    /// Lossless PNG, rgb8, fast deterministic compression.
    Png,
    /// Lossy baseline JPEG, rgb8.
    Jpeg {
        /// JPEG quality 1..=100 (0 only when read from foreign data whose quality is unknown).
        quality: u8,
    },
    /// Uncompressed rgb8 bytes, row-major, `3 * width` bytes per row.
    Raw,
}

impl ImageFormat {
    /// File extension of this format in the folder layout (`png`, `jpg`, `rgb`).
    pub fn extension(&self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Jpeg { .. } => "jpg",
            ImageFormat::Raw => "rgb",
        }
    }

    /// Checks the JPEG quality range; errors name `field`.
    pub fn validate(&self, field: &str) -> Result<()> {
        match self {
            ImageFormat::Jpeg { quality } if !(1..=100).contains(quality) => Err(SynthError::invalid(
                format!("{field}.quality"),
                format!("JPEG quality {quality} is outside 1..=100"),
            )),
            _ => Ok(()),
        }
    }
}

/// An encoded frame image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncodedImage {
    /// How `data` is encoded.
    pub format: ImageFormat,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// The PNG or JPEG file bytes, or the raw rgb8 pixels.
    pub data: Vec<u8>,
}

fn image_err(what: &str, e: impl std::fmt::Display) -> SynthError {
    SynthError::Image(format!("{what}: {e}"))
}

fn check_len(len: usize, w: u32, h: u32, channels: usize, what: &str) -> Result<()> {
    let expected = (w as usize) * (h as usize) * channels;
    if len != expected || w == 0 || h == 0 {
        return Err(SynthError::Image(format!(
            "{what}: {len} bytes for {w}x{h}x{channels} (expected {expected}, non-empty)"
        )));
    }
    Ok(())
}

fn png_encoder(out: &mut Vec<u8>) -> PngEncoder<&mut Vec<u8>> {
    PngEncoder::new_with_quality(out, CompressionType::Fast, FilterType::Adaptive)
}

/// The frames' encoder: fast compression with the Paeth filter on every row. Measured against
/// the adaptive filter on rendered frames (`cargo bench -p koala-synth --bench codec`,
/// docs/performance.md): half the time (2.95 against 5.71 ms a frame), 0.1 % more bytes. The
/// label masks keep the adaptive filter (not measured on them).
fn png_frame_encoder(out: &mut Vec<u8>) -> PngEncoder<&mut Vec<u8>> {
    PngEncoder::new_with_quality(out, CompressionType::Fast, FilterType::Paeth)
}

/// Encodes an 8-bit sRGB image (`RGBRGB…`, row-major) as `format`.
///
/// PNG uses fast compression and is deterministic: the same pixels give the same bytes.
pub fn encode_rgb(rgb: &[u8], width: u32, height: u32, format: ImageFormat) -> Result<EncodedImage> {
    check_len(rgb.len(), width, height, 3, "encode_rgb")?;
    format.validate("image_format")?;
    let data = match format {
        ImageFormat::Raw => rgb.to_vec(),
        ImageFormat::Png => {
            let mut out = Vec::new();
            png_frame_encoder(&mut out)
                .write_image(rgb, width, height, ExtendedColorType::Rgb8)
                .map_err(|e| image_err("PNG encode", e))?;
            out
        }
        ImageFormat::Jpeg { quality } => {
            let mut out = Vec::new();
            JpegEncoder::new_with_quality(&mut out, quality)
                .write_image(rgb, width, height, ExtendedColorType::Rgb8)
                .map_err(|e| image_err("JPEG encode", e))?;
            out
        }
    };
    Ok(EncodedImage { format, width, height, data })
}

/// Encodes many same-sized rgb8 images on the rayon pool. The output order is the input order,
/// and the bytes do not depend on the thread count.
pub fn encode_rgb_par(
    images: &[&[u8]],
    width: u32,
    height: u32,
    format: ImageFormat,
) -> Result<Vec<EncodedImage>> {
    images.par_iter().map(|rgb| encode_rgb(rgb, width, height, format)).collect()
}

/// Width and height stored in an encoded image's header (or its declared size for raw data).
pub fn encoded_dimensions(image: &EncodedImage) -> Result<(u32, u32)> {
    let fmt = match image.format {
        ImageFormat::Raw => {
            check_len(image.data.len(), image.width, image.height, 3, "raw image")?;
            return Ok((image.width, image.height));
        }
        ImageFormat::Png => image::ImageFormat::Png,
        ImageFormat::Jpeg { .. } => image::ImageFormat::Jpeg,
    };
    image::ImageReader::with_format(Cursor::new(&image.data), fmt)
        .into_dimensions()
        .map_err(|e| image_err("image header", e))
}

/// [`decode`] of frame `index` of the dataset at `path`: an error names the dataset and the
/// frame (a truncated or corrupt image is found only when it is decoded, after the reader
/// has moved on).
pub fn decode_frame(path: &Path, index: u64, image: &EncodedImage) -> Result<Vec<u8>> {
    decode(image).map_err(|e| SynthError::dataset(path, format!("frame {index}: {e}")))
}

/// Decodes an encoded image to 8-bit rgb (`RGBRGB…`, row-major). Errors if the stored size
/// differs from the declared `width`×`height`.
pub fn decode(image: &EncodedImage) -> Result<Vec<u8>> {
    let fmt = match image.format {
        ImageFormat::Raw => {
            check_len(image.data.len(), image.width, image.height, 3, "raw image")?;
            return Ok(image.data.clone());
        }
        ImageFormat::Png => image::ImageFormat::Png,
        ImageFormat::Jpeg { .. } => image::ImageFormat::Jpeg,
    };
    let decoded =
        image::load_from_memory_with_format(&image.data, fmt).map_err(|e| image_err("image decode", e))?;
    if (decoded.width(), decoded.height()) != (image.width, image.height) {
        return Err(SynthError::Image(format!(
            "decoded image is {}x{}, declared {}x{}",
            decoded.width(),
            decoded.height(),
            image.width,
            image.height
        )));
    }
    Ok(decoded.into_rgb8().into_raw())
}

/// Encodes a class mask (one byte per pixel) as a mono8 PNG.
pub(crate) fn encode_class_mask(mask: &[u8], width: u32, height: u32) -> Result<Vec<u8>> {
    check_len(mask.len(), width, height, 1, "class mask")?;
    let mut out = Vec::new();
    png_encoder(&mut out)
        .write_image(mask, width, height, ExtendedColorType::L8)
        .map_err(|e| image_err("class mask PNG encode", e))?;
    Ok(out)
}

/// Decodes a mono8 PNG class mask; checks its size.
pub(crate) fn decode_class_mask(png: &[u8], width: u32, height: u32) -> Result<Vec<u8>> {
    let img = image::load_from_memory_with_format(png, image::ImageFormat::Png)
        .map_err(|e| image_err("class mask decode", e))?;
    if (img.width(), img.height()) != (width, height) {
        return Err(SynthError::Image(format!(
            "class mask is {}x{}, expected {width}x{height}",
            img.width(),
            img.height()
        )));
    }
    match img {
        image::DynamicImage::ImageLuma8(buf) => Ok(buf.into_raw()),
        other => Err(SynthError::Image(format!("class mask is {:?}, expected mono8", other.color()))),
    }
}

/// The per-frame table of a compact id mask: local index `i` in the 16-bit PNG stands for
/// granule id `ids[i]`. Ids are decimal strings so that JSON readers limited to 2^53 (browsers,
/// Foxglove) keep them exact.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct IdTable {
    /// Frame index.
    pub index: u64,
    /// Granule ids by local index, ascending.
    pub ids: Vec<String>,
}

/// Encodes a granule-id mask as a 16-bit PNG of local indices plus its id table.
pub(crate) fn encode_id_mask(ids: &[u64], width: u32, height: u32, index: u64) -> Result<(Vec<u8>, IdTable)> {
    check_len(ids.len(), width, height, 1, "id mask")?;
    // The distinct ids, ascending. Granules cover runs of pixels, so only the first pixel of
    // each run is collected (a few hundred values instead of a sort of every pixel).
    let mut distinct: Vec<u64> = Vec::new();
    let mut previous = None;
    for &id in ids {
        if previous != Some(id) {
            distinct.push(id);
            previous = Some(id);
        }
    }
    distinct.sort_unstable();
    distinct.dedup();
    if distinct.len() > MAX_IDS_PER_FRAME {
        return Err(SynthError::Image(format!(
            "id mask of frame {index} holds {} distinct ids, more than {MAX_IDS_PER_FRAME}",
            distinct.len()
        )));
    }
    let mut bytes = Vec::with_capacity(ids.len() * 2);
    let mut last = (u64::MAX, 0_u16);
    for &id in ids {
        if id != last.0 || bytes.is_empty() {
            // Present by construction; `MAX_IDS_PER_FRAME` keeps the index within u16.
            let i = distinct.binary_search(&id).unwrap_or(0);
            last = (id, i as u16);
        }
        bytes.extend_from_slice(&last.1.to_ne_bytes());
    }
    let mut out = Vec::new();
    png_encoder(&mut out)
        .write_image(&bytes, width, height, ExtendedColorType::L16)
        .map_err(|e| image_err("id mask PNG encode", e))?;
    let table = IdTable { index, ids: distinct.iter().map(|id| id.to_string()).collect() };
    Ok((out, table))
}

/// Decodes a 16-bit local-index PNG and its id table back to per-pixel granule ids.
pub(crate) fn decode_id_mask(png: &[u8], table: &IdTable, width: u32, height: u32) -> Result<Vec<u64>> {
    let ids: Vec<u64> = table
        .ids
        .iter()
        .map(|s| s.parse::<u64>().map_err(|e| SynthError::Image(format!("id table entry `{s}`: {e}"))))
        .collect::<Result<_>>()?;
    let img = image::load_from_memory_with_format(png, image::ImageFormat::Png)
        .map_err(|e| image_err("id mask decode", e))?;
    if (img.width(), img.height()) != (width, height) {
        return Err(SynthError::Image(format!(
            "id mask is {}x{}, expected {width}x{height}",
            img.width(),
            img.height()
        )));
    }
    let buf = match img {
        image::DynamicImage::ImageLuma16(buf) => buf.into_raw(),
        other => {
            return Err(SynthError::Image(format!("id mask is {:?}, expected 16-bit mono", other.color())));
        }
    };
    buf.iter()
        .map(|&i| {
            ids.get(i as usize).copied().ok_or_else(|| {
                SynthError::Image(format!("id mask local index {i} is outside its table of {}", ids.len()))
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_rgb(w: u32, h: u32) -> Vec<u8> {
        (0..w * h * 3).map(|i| ((i * 7 + i / 5) % 251) as u8).collect()
    }

    #[test]
    fn png_and_raw_round_trip_exactly() {
        let rgb = test_rgb(33, 17);
        for format in [ImageFormat::Png, ImageFormat::Raw] {
            let enc = encode_rgb(&rgb, 33, 17, format).unwrap();
            assert_eq!(encoded_dimensions(&enc).unwrap(), (33, 17));
            assert_eq!(decode(&enc).unwrap(), rgb, "{format:?}");
        }
    }

    #[test]
    fn png_is_deterministic_and_parallel_matches_serial() {
        let a = test_rgb(40, 30);
        let b: Vec<u8> = a.iter().map(|v| v.wrapping_add(3)).collect();
        let serial = [
            encode_rgb(&a, 40, 30, ImageFormat::Png).unwrap(),
            encode_rgb(&b, 40, 30, ImageFormat::Png).unwrap(),
        ];
        let par = encode_rgb_par(&[&a, &b], 40, 30, ImageFormat::Png).unwrap();
        assert_eq!(par, serial);
        assert_ne!(par[0].data, par[1].data);
        assert_eq!(&par[0].data[..8], b"\x89PNG\r\n\x1a\n");
    }

    #[test]
    fn jpeg_is_close_to_the_original() {
        let rgb: Vec<u8> = (0..64 * 48).flat_map(|i| [(i % 64 * 4) as u8, 128, (i / 64 * 5) as u8]).collect();
        let enc = encode_rgb(&rgb, 64, 48, ImageFormat::Jpeg { quality: 95 }).unwrap();
        assert_eq!(&enc.data[..2], &[0xff, 0xd8]);
        let dec = decode(&enc).unwrap();
        let mean_err: f64 =
            rgb.iter().zip(&dec).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / rgb.len() as f64;
        assert!(mean_err < 3.0, "mean abs error {mean_err}");
    }

    #[test]
    fn bad_sizes_and_quality_are_refused() {
        assert!(encode_rgb(&[0; 10], 2, 2, ImageFormat::Png).is_err());
        assert!(encode_rgb(&[], 0, 0, ImageFormat::Raw).is_err());
        assert!(matches!(
            encode_rgb(&[0; 12], 2, 2, ImageFormat::Jpeg { quality: 0 }),
            Err(SynthError::InvalidParameter { .. })
        ));
        let mut enc = encode_rgb(&test_rgb(8, 8), 8, 8, ImageFormat::Png).unwrap();
        enc.width = 9;
        assert!(decode(&enc).is_err());
        enc.data.truncate(20);
        assert!(decode(&enc).is_err());
    }

    #[test]
    fn masks_round_trip() {
        let (w, h) = (13, 7);
        let class: Vec<u8> = (0..w * h).map(|i| (i % 5) as u8).collect();
        let png = encode_class_mask(&class, w, h).unwrap();
        assert_eq!(decode_class_mask(&png, w, h).unwrap(), class);
        assert!(decode_class_mask(&png, w + 1, h).is_err());

        let ids: Vec<u64> =
            (0..w * h).map(|i| if i % 3 == 0 { 0 } else { u64::MAX - (i as u64 % 4) }).collect();
        let (png16, table) = encode_id_mask(&ids, w, h, 42).unwrap();
        assert_eq!(table.ids.len(), 5);
        assert_eq!(table.ids[0], "0");
        assert_eq!(decode_id_mask(&png16, &table, w, h).unwrap(), ids);
        let short = IdTable { index: 42, ids: table.ids[..2].to_vec() };
        assert!(decode_id_mask(&png16, &short, w, h).is_err());
    }
}

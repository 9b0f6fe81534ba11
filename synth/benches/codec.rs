//! Frame encoding: the PNG settings `koala synth` could write a frame with, against its own
//! (fast compression, adaptive filter) and raw bytes, on rendered frames: median milliseconds a
//! frame and mean bytes. Issue 12 asks to choose the encoding by measurement; the table is in
//! `docs/performance.md`.
//!
//! Run with `cargo bench -p koala-synth --profile dev --bench codec` (one thread: encoding one
//! frame is serial; `koala synth` encodes frames in parallel).

use std::sync::Arc;
use std::time::Instant;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use koala_synth::{Camera, CameraConfig, ConstantVelocity, Floor, FloorRecipe, FrameRequest, RobotPose};

/// Frames rendered and encoded.
const FRAMES: u64 = 30;

fn main() {
    let floor = match Floor::new(1, FloorRecipe::default()) {
        Ok(f) => Arc::new(f),
        Err(e) => return eprintln!("floor: {e}"),
    };
    let camera = match Camera::new(CameraConfig::default()) {
        Ok(c) => c,
        Err(e) => return eprintln!("camera: {e}"),
    };
    let motion = ConstantVelocity {
        start: RobotPose::planar(2.0, 3.0, 0.3),
        velocity_m_s: [0.3 * 0.3_f64.cos(), 0.3 * 0.3_f64.sin()],
        yaw_rate_rad_s: 0.2,
        duration_s: 60.0,
    };
    let mut cache = camera.tile_cache(floor);
    let frames: Vec<_> = (0..FRAMES)
        .map(|k| {
            let request = FrameRequest { index: k, noise_seed: k.wrapping_mul(0x9e37_79b9), labels: false };
            camera.render(&mut cache, &motion, &request)
        })
        .collect();
    let (w, h) = (frames[0].width_px, frames[0].height_px);
    let cases: [(&str, Option<(CompressionType, FilterType)>); 9] = [
        ("png fast, adaptive (koala's)", Some((CompressionType::Fast, FilterType::Adaptive))),
        ("png fast, sub", Some((CompressionType::Fast, FilterType::Sub))),
        ("png fast, up", Some((CompressionType::Fast, FilterType::Up))),
        ("png fast, paeth", Some((CompressionType::Fast, FilterType::Paeth))),
        ("png fast, no filter", Some((CompressionType::Fast, FilterType::NoFilter))),
        ("png level 1, adaptive", Some((CompressionType::Level(1), FilterType::Adaptive))),
        ("png default, adaptive", Some((CompressionType::Default, FilterType::Adaptive))),
        ("png uncompressed", Some((CompressionType::Uncompressed, FilterType::NoFilter))),
        ("raw rgb8", None),
    ];
    println!("{:<30} {:>10} {:>12} {:>8}", "encoding", "ms/frame", "bytes/frame", "ratio");
    for (name, case) in cases {
        let mut ms = Vec::new();
        let mut bytes = 0usize;
        for f in &frames {
            let t = Instant::now();
            let out = match case {
                Some((c, filter)) => {
                    let mut out = Vec::new();
                    if let Err(e) = PngEncoder::new_with_quality(&mut out, c, filter).write_image(
                        &f.rgb,
                        w,
                        h,
                        ExtendedColorType::Rgb8,
                    ) {
                        return eprintln!("{name}: {e}");
                    }
                    out
                }
                None => f.rgb.clone(),
            };
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            bytes += std::hint::black_box(out).len();
        }
        ms.sort_by(f64::total_cmp);
        let mean = bytes as f64 / FRAMES as f64;
        println!("{name:<30} {:>10.2} {mean:>12.0} {:>8.2}", ms[ms.len() / 2], mean / (3 * w * h) as f64);
    }
}

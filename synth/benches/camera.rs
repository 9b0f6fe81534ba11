//! Camera throughput: frames per second of the full camera model on a realistic moving
//! sequence (consecutive frames at 0.3 m/s with a slow turn, so they share tiles), with a
//! per-stage breakdown. Baselines beside it: the ideal `clean()` render, and the same full model
//! with labels.
//!
//! Run with `cargo bench -p koala-synth --bench camera` (set `RAYON_NUM_THREADS=1` for a
//! per-core number: only the tile drawing inside `prefetch` is parallel).

use std::sync::Arc;
use std::time::{Duration, Instant};

use koala_synth::camera::StageTimes;
use koala_synth::{Camera, CameraConfig, ConstantVelocity, Floor, FloorRecipe, FrameRequest, RobotPose};

/// Frames rendered before timing (fills the tile cache).
const WARMUP_FRAMES: u64 = 10;
/// Frames timed per case.
const TIMED_FRAMES: u64 = 120;

fn ms(d: Duration, frames: u64) -> f64 {
    d.as_secs_f64() * 1e3 / frames as f64
}

fn run(name: &str, config: CameraConfig, labels: bool, floor: &Arc<Floor>) {
    let turning = ConstantVelocity {
        start: RobotPose::planar(2.0, 3.0, 0.3),
        velocity_m_s: [0.3 * 0.3_f64.cos(), 0.3 * 0.3_f64.sin()],
        yaw_rate_rad_s: 0.2,
        duration_s: 60.0,
    };
    run_on(name, config, labels, floor, &turning);
}

fn run_on(name: &str, config: CameraConfig, labels: bool, floor: &Arc<Floor>, motion: &ConstantVelocity) {
    let camera = match Camera::new(config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{name}: invalid camera config: {e}");
            return;
        }
    };
    let mut cache = camera.tile_cache(floor.clone());
    let request = |index: u64| FrameRequest { index, noise_seed: index.wrapping_mul(0x9e37_79b9), labels };
    for k in 0..WARMUP_FRAMES {
        let _ = camera.render(&mut cache, motion, &request(k));
    }
    let mut stages = StageTimes::default();
    let mut checksum = 0_u64;
    let drawn_before = cache.tiles_drawn();
    let clock = Instant::now();
    for k in WARMUP_FRAMES..WARMUP_FRAMES + TIMED_FRAMES {
        let (frame, t) = camera.render_timed(&mut cache, motion, &request(k));
        stages += t;
        checksum = checksum.wrapping_add(frame.rgb.iter().map(|&v| u64::from(v)).sum::<u64>());
    }
    let wall = clock.elapsed();
    let n = TIMED_FRAMES;
    let tiles_per_frame = (cache.tiles_drawn() - drawn_before) as f64 / n as f64;
    println!(
        "{name:<24} {:>7.1} frames/s  {:>6.2} ms/frame | tiles {:>5.2}  exposure {:>5.2}  noise+adc {:>5.2}  \
         isp {:>5.2}  undistort {:>5.2}  labels {:>5.2} ms | {tiles_per_frame:.1} tiles drawn/frame (checksum {checksum})",
        n as f64 / wall.as_secs_f64(),
        ms(wall, n),
        ms(stages.floor_tiles, n),
        ms(stages.exposure, n),
        ms(stages.noise_adc, n),
        ms(stages.isp, n),
        ms(stages.undistort, n),
        ms(stages.labels, n),
    );
}

fn main() {
    // The library never reads the environment: the bench honours KOALA_NATIVE_SIMD=off itself.
    if std::env::var("KOALA_NATIVE_SIMD").is_ok_and(|v| v.trim().eq_ignore_ascii_case("off")) {
        koala_synth::simd::force_baseline(true);
    }
    let floor = match Floor::new(7, FloorRecipe::default()) {
        Ok(f) => Arc::new(f),
        Err(e) => {
            eprintln!("invalid floor: {e}");
            return;
        }
    };
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into());
    println!(
        "camera bench: {TIMED_FRAMES} frames at 0.3 m/s, 632x480, rayon threads: {threads}, simd: {}",
        koala_synth::simd::isa()
    );
    run("full model", CameraConfig::default(), false, &floor);
    // A mapping lane: straight at 0.2 m/s along the robot's x (the 1-D motion-blur path).
    let lane = ConstantVelocity {
        start: RobotPose::planar(2.0, 3.0, 0.3),
        velocity_m_s: [0.2 * 0.3_f64.cos(), 0.2 * 0.3_f64.sin()],
        yaw_rate_rad_s: 0.0,
        duration_s: 60.0,
    };
    run_on("full model, straight lane", CameraConfig::default(), false, &floor, &lane);
    run("full model + labels", CameraConfig::default(), true, &floor);
    run("clean (ideal floor)", CameraConfig::default().clean(), false, &floor);
}

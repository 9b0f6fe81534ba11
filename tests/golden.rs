//! Golden outputs of `ci-small`: digests of full frames and masks, and one thumbnail.
//!
//! They change only on purpose: regenerate with `KOALA_BLESS=1 cargo test golden` and explain
//! why in the commit. Digests are exact for this machine's architecture (x86-64); the
//! thumbnail is compared with a tolerance.

use std::fmt::Write as _;
use std::sync::Arc;

use koala_scenarios::synth::{PreparedRun, World};

use crate::util::{blessing, golden_dir, sha256_hex};

/// (run, frame index): a mapping frame at the start and mid-run, and evaluation frames on the
/// floor as mapped and "weeks later".
const FRAMES: &[(&str, u64)] = &[("map", 0), ("map", 2000), ("eval-a", 120), ("eval-b", 300)];

/// The thumbnail frame and its size.
const THUMB: (&str, u64) = ("eval-a", 120);
const THUMB_SIZE: (u32, u32) = (158, 120);

/// Tolerance of the thumbnail: mean and largest absolute difference per channel, 8-bit.
const THUMB_MEAN_TOLERANCE: f64 = 1.0;
const THUMB_MAX_TOLERANCE: u8 = 40;

#[test]
fn ci_small_frames_match_their_golden_digests_and_thumbnail() {
    let scenario = koala_scenarios::load("ci-small").unwrap();
    let world = World::new(&scenario).unwrap();
    let plans = scenario.runs().unwrap();
    let mut digest = String::from("# run index width height rgb_sha256 class_sha256 ids_sha256\n");
    let mut thumb = None;
    for &(name, index) in FRAMES {
        let plan = plans.iter().find(|p| p.name == name).unwrap().clone();
        let run = PreparedRun::new(&scenario, &world.camera, plan).unwrap();
        assert!(run.frame_indices.contains(&index), "{name} has no frame {index}");
        let mut cache = world.camera.tile_cache(Arc::clone(world.floor_for(&run.plan)));
        let frame = run.render_frame(&scenario, &world.camera, &mut cache, index);
        let ids: Vec<u8> = frame.id_mask.as_ref().unwrap().iter().flat_map(|id| id.to_le_bytes()).collect();
        writeln!(
            digest,
            "{name} {index} {} {} {} {} {}",
            frame.width_px,
            frame.height_px,
            sha256_hex(&frame.rgb),
            sha256_hex(frame.class_mask.as_ref().unwrap()),
            sha256_hex(&ids)
        )
        .unwrap();
        if (name, index) == THUMB {
            let img = image::RgbImage::from_raw(frame.width_px, frame.height_px, frame.rgb.clone()).unwrap();
            thumb = Some(image::imageops::resize(
                &img,
                THUMB_SIZE.0,
                THUMB_SIZE.1,
                image::imageops::FilterType::Triangle,
            ));
        }
    }
    let thumb = thumb.unwrap();
    let digest_path = golden_dir().join("ci-small-frames.txt");
    let thumb_path = golden_dir().join("ci-small-thumb.png");
    if blessing() {
        std::fs::create_dir_all(golden_dir()).unwrap();
        std::fs::write(&digest_path, &digest).unwrap();
        thumb.save(&thumb_path).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&digest_path)
        .unwrap_or_else(|e| panic!("{}: {e} (bless with KOALA_BLESS=1)", digest_path.display()));
    let want_thumb = image::open(&thumb_path).unwrap().to_rgb8();
    assert_eq!(want_thumb.dimensions(), thumb.dimensions());
    let diffs: Vec<u8> =
        want_thumb.as_raw().iter().zip(thumb.as_raw()).map(|(a, b)| a.abs_diff(*b)).collect();
    let mean = diffs.iter().map(|&d| f64::from(d)).sum::<f64>() / diffs.len() as f64;
    let max = diffs.iter().copied().max().unwrap_or(0);
    assert!(
        mean <= THUMB_MEAN_TOLERANCE && max <= THUMB_MAX_TOLERANCE,
        "thumbnail differs: mean {mean:.3}, max {max}"
    );
    assert_eq!(digest, want, "frame digests differ from {}", digest_path.display());
}

//! Tests of map building, the file format and its refusals.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::test_floor::{TestFloor, zigzag_poses};
use super::*;
use crate::types::DescriptorKind;

/// A map of `n` random keypoints (no images needed).
fn random_map(n: usize, seed: u64) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let keypoints = (0..n)
        .map(|_| MapKeypoint {
            position_in_world_m: [rng.random::<f64>() * 12.0, rng.random::<f64>() * 12.0],
            member_count: rng.random_range(4..30),
            spread_m: rng.random::<f64>() * 1e-3,
        })
        .collect();
    let mut data: Vec<f32> = (0..n * 128).map(|_| rng.random::<f32>()).collect();
    data.chunks_exact_mut(128).for_each(normalize);
    Map {
        method: Method::CensureSift,
        calibration: PixelCalibration::paper(),
        keypoints,
        descriptors: DescriptorSet { kind: DescriptorKind::Sift, data },
        stats: MapStats { frames: 9, keypoints: 4 * n as u64 + 3, clusters: n as u64, ..Default::default() },
        config: MapConfig::default(),
        models: Vec::new(),
    }
}

fn floor_frames(n: usize) -> (Vec<Vec<u8>>, Vec<Pose2>) {
    let floor = TestFloor::new(3, 0.10, 0.07);
    let cal = PixelCalibration::paper();
    let poses: Vec<Pose2> =
        zigzag_poses([0.03, 0.07], [0.03, 0.04], 0.01, 0.005, 1).into_iter().take(n).collect();
    let images = poses.iter().enumerate().map(|(i, p)| floor.render(&cal, p, 3, i as u64)).collect();
    (images, poses)
}

/// Map frames of the paper's calibration, with ids from `first_id` on.
fn map_frames<'a>(images: &'a [Vec<u8>], poses: &[Pose2], first_id: u64) -> Vec<MapFrame<'a>> {
    let cal = PixelCalibration::paper();
    images
        .iter()
        .zip(poses)
        .enumerate()
        .map(|(i, (img, p))| MapFrame {
            image: RgbImageView::new(cal.width_px, cal.height_px, img).unwrap(),
            world_from_camera: *p,
            frame_id: first_id + i as u64,
        })
        .collect()
}

fn build(images: &[Vec<u8>], poses: &[Pose2], batch: usize) -> Map {
    let cal = PixelCalibration::paper();
    let frames = map_frames(images, poses, 100);
    let mut b = MapBuilder::new(Method::SiftSift, cal, MapConfig::default()).unwrap();
    for chunk in frames.chunks(batch) {
        b.add_frames(chunk).unwrap();
    }
    b.finish().unwrap()
}

#[test]
fn map_building_is_bitwise_independent_of_threads_and_batching() {
    let (images, poses) = floor_frames(10);
    let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let one = pool(1).install(|| build(&images, &poses, 10));
    let two = pool(2).install(|| build(&images, &poses, 10));
    let batched = pool(2).install(|| build(&images, &poses, 3));
    assert!(one.stats.clusters >= 20, "{:?}", one.stats);
    assert_eq!(one.stats.frames, 10);
    assert!(one.stats.keypoints >= 4 * one.stats.clusters);
    let bytes = one.to_bytes().unwrap();
    assert_eq!(bytes, two.to_bytes().unwrap());
    assert_eq!(bytes, batched.to_bytes().unwrap());
    // Merged keypoints lie on the floor window that was mapped; most have a sub-millimetre
    // spread (a few merge neighbouring look-alike granules within the 5 mm radius).
    let mut spreads: Vec<f64> = one.keypoints.iter().map(|k| k.spread_m).collect();
    spreads.sort_by(f64::total_cmp);
    assert!(spreads[spreads.len() / 2] < 0.5e-3, "median spread {} m", spreads[spreads.len() / 2]);
    for k in &one.keypoints {
        assert!(k.member_count >= 4, "{k:?}");
        let [x, y] = k.position_in_world_m;
        assert!((0.0..0.10).contains(&x) && (0.0..0.07).contains(&y), "{k:?}");
    }
}

#[test]
fn maps_from_one_shared_extraction_pass_equal_maps_built_alone() {
    let (images, poses) = floor_frames(8);
    let cal = PixelCalibration::paper();
    let frames = map_frames(&images, &poses, 0);
    let methods = [Method::SiftSift, Method::CensureSift];
    let extractors: Vec<Extractor> = methods.iter().map(|m| m.extractor(&cal).unwrap()).collect();
    let mut shared: Vec<MapBuilder> = extractors
        .iter()
        .map(|e| MapBuilder::with_extractor(e.clone(), cal.clone(), MapConfig::default()).unwrap())
        .collect();
    let mut per_method: Vec<Vec<(Vec<Keypoint>, DescriptorSet)>> = vec![Vec::new(); methods.len()];
    for f in &frames {
        for (m, out) in Extractor::extract_many(&extractors, f.image).unwrap().into_iter().enumerate() {
            per_method[m].push((out.keypoints, out.descriptors));
        }
    }
    for ((b, features), m) in shared.iter_mut().zip(per_method).zip(methods) {
        // A count or a descriptor kind that does not fit is refused, and nothing is added.
        assert!(b.add_extracted(&frames, features[1..].to_vec()).is_err(), "{m}");
        let mut wrong = features.clone();
        wrong[0].1.kind = DescriptorKind::Sim;
        let err = b.add_extracted(&frames, wrong).unwrap_err();
        assert!(err.to_string().contains("features.descriptors"), "{err}");
        assert_eq!(b.frames(), 0);
        b.add_extracted(&frames, features).unwrap();
    }
    for (b, m) in shared.into_iter().zip(methods) {
        let mut alone = MapBuilder::new(m, cal.clone(), MapConfig::default()).unwrap();
        alone.add_frames(&frames).unwrap();
        let (a, s) = (alone.finish().unwrap(), b.finish().unwrap());
        assert!(a.stats.clusters > 0, "{m}: {:?}", a.stats);
        assert_eq!(a.to_bytes().unwrap(), s.to_bytes().unwrap(), "{m}");
    }
}

#[test]
fn builder_refuses_duplicate_ids_and_wrong_sizes() {
    let cal = PixelCalibration::paper();
    let img = vec![0u8; 3 * 632 * 480];
    let small = vec![0u8; 3 * 10 * 10];
    let frame = |data: &'static [u8], w, h, id| MapFrame {
        image: RgbImageView { width: w, height: h, data },
        world_from_camera: Pose2::identity(),
        frame_id: id,
    };
    let img: &'static [u8] = img.leak();
    let small: &'static [u8] = small.leak();
    let mut b = MapBuilder::new(Method::SiftSift, cal.clone(), MapConfig::default()).unwrap();
    b.add_frames(&[frame(img, 632, 480, 1)]).unwrap();
    let dup = b.add_frames(&[frame(img, 632, 480, 1)]).unwrap_err();
    assert!(matches!(dup, LocalizeError::InvalidParameter { ref field, .. } if field == "frames.frame_id"));
    let wrong = b.add_frames(&[frame(small, 10, 10, 2)]).unwrap_err();
    assert!(matches!(wrong, LocalizeError::ShapeMismatch { .. }), "{wrong}");
    // A pose that is not finite (issue 14, item 9) names the frame, and adds nothing.
    for bad in [
        Pose2::new(nalgebra::Vector2::new(f64::NAN, 0.0), 0.0),
        Pose2::new(nalgebra::Vector2::new(0.0, 1.0), f64::INFINITY),
    ] {
        let f = MapFrame { world_from_camera: bad, ..frame(img, 632, 480, 3) };
        let e = b.add_frames(&[f]).unwrap_err();
        assert!(
            matches!(e, LocalizeError::InvalidParameter { ref field, ref reason } if field == "frames.world_from_camera" && reason.contains("frame 3")),
            "{e}"
        );
    }
    assert_eq!(b.frames(), 1);
    let mut bad_cal = cal;
    bad_cal.m_per_px_x = 0.0;
    assert!(MapBuilder::new(Method::SiftSift, bad_cal, MapConfig::default()).is_err());
    // A black frame has no keypoints: the map is empty, and still saves and loads.
    let empty = b.finish().unwrap();
    assert!(empty.is_empty() && empty.stats.frames == 1);
    let back = Map::from_bytes(&empty.to_bytes().unwrap(), Path::new("empty.map")).unwrap();
    assert_eq!(back, empty);
}

#[cfg(target_os = "linux")]
#[test]
fn a_killed_writers_temporary_is_removed_by_the_next_save() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.koalamap");
    // A process id that does not run (above the kernel's pid_max), one that always runs
    // (init: a live writer's temporary is kept), and this one's (renamed by the save).
    let dead = dir.path().join(".a.koalamap.tmp-4194305");
    let running = dir.path().join(".a.koalamap.tmp-1");
    let own = dir.path().join(format!(".a.koalamap.tmp-{}", std::process::id()));
    let other = dir.path().join(".b.koalamap.tmp-4194305");
    for p in [&dead, &running, &other] {
        std::fs::write(p, b"half a map").unwrap();
    }
    random_map(10, 2).save(&path).unwrap();
    assert!(!dead.exists() && running.exists() && other.exists() && !own.exists() && path.is_file());
}

#[test]
fn save_load_round_trip_is_exact_and_method_is_checked() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.koalamap");
    let map = random_map(300, 1);
    map.save(&path).unwrap();
    let back = Map::load(&path).unwrap();
    assert_eq!(back, map);
    for (a, b) in back.descriptors.data.iter().zip(&map.descriptors.data) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
    assert_eq!(std::fs::read(&path).unwrap(), map.to_bytes().unwrap());
    // No temporary file is left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    assert_eq!(Map::load_for(&path, Method::CensureSift).unwrap(), map);
    let err = Map::load_for(&path, Method::SiftSift).unwrap_err();
    assert_eq!(
        err,
        LocalizeError::MethodMismatch {
            path: path.clone(),
            expected: Method::SiftSift.name().to_owned(),
            found: Method::CensureSift.name().to_owned()
        }
    );
    assert!(matches!(Map::load(&dir.path().join("missing")), Err(LocalizeError::MapFile { .. })));
    assert_eq!(map.bytes(), 300 * std::mem::size_of::<MapKeypoint>() + 300 * 128 * 4);
}

fn reason(bytes: &[u8]) -> String {
    match Map::from_bytes(bytes, Path::new("/maps/x.koalamap")) {
        Err(LocalizeError::MapFile { path, reason }) => {
            assert_eq!(path, Path::new("/maps/x.koalamap"));
            reason
        }
        other => panic!("not refused as a map file: {other:?}"),
    }
}

#[test]
fn truncated_flipped_and_forged_files_are_refused() {
    let bytes = random_map(40, 2).to_bytes().unwrap();
    // Every cut point in the preamble and header, then every 37th byte.
    for cut in (0..200).chain((200..bytes.len()).step_by(37)) {
        let r = reason(&bytes[..cut]);
        assert!(r.contains("truncated") || r.contains("magic") || r.contains("header"), "cut {cut}: {r}");
    }
    // Random single-byte flips anywhere.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..300 {
        let mut b = bytes.clone();
        let i = rng.random_range(0..b.len());
        b[i] ^= 1 << rng.random_range(0..8);
        reason(&b);
    }
    assert!(reason(&[b'X'; 100]).contains("magic"));
    let mut v2 = bytes.clone();
    v2[8] = 2;
    assert!(reason(&v2).contains("version 2"));
    let mut long = bytes.clone();
    long.push(0);
    assert!(reason(&long).contains("trailing"));
    // A forged header (one keypoint fewer) with a valid checksum: the shape does not match.
    let text = String::from_utf8_lossy(&bytes).into_owned();
    assert!(text.contains("\"keypoint_count\":40"));
    let forged = rewrite_header(&bytes, |h| h.replace("\"keypoint_count\":40", "\"keypoint_count\":39"));
    assert!(reason(&forged).contains("trailing"));
    let forged = rewrite_header(&bytes, |h| h.replace("\"dim\":128", "\"dim\":64"));
    assert!(reason(&forged).contains("trailing"), "{}", reason(&forged));
    let forged = rewrite_header(&bytes, |h| h.replace("\"method\"", "\"methods\""));
    assert!(reason(&forged).contains("malformed header"));
}

#[test]
fn non_finite_values_with_a_valid_checksum_are_refused() {
    let mut map = random_map(5, 3);
    map.descriptors.data[2 * 128 + 7] = f32::NAN;
    let r = reason(&map.to_bytes().unwrap());
    assert!(r.contains("descriptor 2: a value is not finite"), "{r}");
    let mut map = random_map(5, 3);
    map.keypoints[4].position_in_world_m[1] = f64::INFINITY;
    let r = reason(&map.to_bytes().unwrap());
    assert!(r.contains("keypoint 4: position or spread is not finite"), "{r}");
}

/// The file with its header text replaced and a fresh checksum.
fn rewrite_header(bytes: &[u8], f: impl Fn(&str) -> String) -> Vec<u8> {
    use sha2::{Digest, Sha256};
    let len = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let header = f(std::str::from_utf8(&bytes[20..20 + len]).unwrap());
    let mut out = bytes[..12].to_vec();
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&bytes[20 + len..bytes.len() - 32]);
    let digest = Sha256::digest(&out);
    out.extend_from_slice(&digest);
    out
}

#[test]
fn parts_saved_loaded_and_added_in_order_give_the_same_map_bytes() {
    let (images, poses) = floor_frames(10);
    let cal = PixelCalibration::paper();
    let whole = build(&images, &poses, 10).to_bytes().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let main = MapBuilder::new(Method::SiftSift, cal.clone(), MapConfig::default()).unwrap();
    let mut joined = main.empty_like();
    // Two parts, the first built on its own, each through a file.
    let frames = map_frames(&images, &poses, 100);
    for (i, chunk) in [&frames[..4], &frames[4..]].into_iter().enumerate() {
        let mut b = main.empty_like();
        b.add_frames(chunk).unwrap();
        let mut part = b.into_part();
        part.provenance = format!("part {i}");
        let path = dir.path().join(format!("{i}.koalapart"));
        part.save(&path).unwrap();
        let back = MapPart::load(&path).unwrap();
        assert_eq!(back, part);
        joined.add_part(back).unwrap();
    }
    assert_eq!(joined.finish().unwrap().to_bytes().unwrap(), whole);
}

#[test]
fn a_part_of_another_method_a_seen_frame_or_bad_bytes_is_refused() {
    let (images, poses) = floor_frames(3);
    let cal = PixelCalibration::paper();
    let mut b = MapBuilder::new(Method::SiftSift, cal.clone(), MapConfig::default()).unwrap();
    b.add_frames(&map_frames(&images, &poses, 0)).unwrap();
    let part = b.empty_like();
    let mut again = part.empty_like();
    again.add_frames(&map_frames(&images[..1], &poses[..1], 0)).unwrap();
    let again = again.into_part();
    // Frame 0 is in `b` already.
    let e = b.add_part(again.clone()).unwrap_err().to_string();
    assert!(e.contains("frame id 0"), "{e}");
    let mut other = MapBuilder::new(Method::CensureSift, cal, MapConfig::default()).unwrap();
    let e = other.add_part(again.clone()).unwrap_err().to_string();
    assert!(e.contains("part.method"), "{e}");
    // A keypoint naming a frame the part lacks.
    let mut broken = again.clone();
    broken.keypoint_frames[0] = 5;
    assert!(broken.validate().unwrap_err().to_string().contains("part.keypoint_frames"));
    // Files: every truncation and a flipped byte name the file, never panic.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.koalapart");
    again.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 7, 19, 40, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let e = MapPart::load(&path).unwrap_err().to_string();
        assert!(e.contains("p.koalapart"), "cut {cut}: {e}");
    }
    let mut flipped = bytes.clone();
    let at = bytes.len() - 40;
    flipped[at] ^= 1;
    std::fs::write(&path, &flipped).unwrap();
    assert!(MapPart::load(&path).unwrap_err().to_string().contains("checksum"));
    std::fs::write(&path, b"KOALAMAP and more").unwrap();
    assert!(MapPart::load(&path).unwrap_err().to_string().contains("bad magic"));
}

//! Tests of the compact map: conversion, the file, memory-mapped search and the refusals.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::calibration::PixelCalibration;
use crate::geometry::{BruteForceIndex, KnnIndex, Neighbor, normalize};
use crate::types::{DescriptorKind, DescriptorSet};

/// A SEG-SIM-3 map of `n` keypoints: descriptors around `n / 8` centres (as a map's
/// near-duplicate granules), random positions over 12 m.
pub(super) fn sim_map(n: usize, seed: u64) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dim = 30;
    let centres: Vec<f32> = (0..(n / 8).max(1) * dim).map(|_| rng.random::<f32>() - 0.5).collect();
    let mut data = Vec::with_capacity(n * dim);
    for _ in 0..n {
        let c = rng.random_range(0..centres.len() / dim);
        data.extend((0..dim).map(|d| centres[c * dim + d] + (rng.random::<f32>() - 0.5) * 0.1));
    }
    data.chunks_exact_mut(dim).for_each(normalize);
    let keypoints = (0..n)
        .map(|_| MapKeypoint {
            position_in_world_m: [3.0 + rng.random::<f64>() * 12.0, -2.0 + rng.random::<f64>() * 12.0],
            member_count: rng.random_range(4..30),
            spread_m: rng.random::<f64>() * 1e-3,
        })
        .collect();
    let stamp = |name: &str| ModelStamp { name: name.into(), sha256: "ab".repeat(32) };
    Map {
        method: Method::SegSim3,
        calibration: PixelCalibration::paper(),
        keypoints,
        descriptors: DescriptorSet { kind: DescriptorKind::Sim, data },
        stats: MapStats { frames: 9, keypoints: 4 * n as u64, clusters: n as u64, ..Default::default() },
        config: MapConfig::default(),
        models: vec![stamp("seg.onnx"), stamp("sim-3.onnx")],
    }
}

fn queries(map: &Map, m: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dim = 30;
    let mut q = Vec::with_capacity(m * dim);
    for _ in 0..m {
        let r = rng.random_range(0..map.len());
        q.extend(
            map.descriptors.data[r * dim..(r + 1) * dim]
                .iter()
                .map(|v| v + (rng.random::<f32>() - 0.5) * 0.05),
        );
    }
    q
}

fn recall(got: &[Vec<Neighbor>], truth: &[Vec<Neighbor>]) -> f64 {
    let hits: usize = got
        .iter()
        .zip(truth)
        .map(|(g, t)| g.iter().filter(|(i, _)| t.iter().any(|(j, _)| i == j)).count())
        .sum();
    hits as f64 / truth.iter().map(Vec::len).sum::<usize>() as f64
}

#[test]
fn a_compact_map_round_trips_memory_mapped_and_searches_as_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.koalamap");
    let map = sim_map(4000, 1);
    let params = compact_ivf_params(map.len());
    assert_eq!((params.nlist, params.nprobe, params.codes), (126, 64, Codes::I8));
    assert_eq!(compact_ivf_params(5_000_000).nprobe, 94);
    // `koala map compact --nlist N` probes by the same rule for its own N, at most N.
    assert_eq!((compact_nprobe(8944), compact_nprobe(1000), compact_nprobe(10)), (187, 64, 10));
    let compact = CompactMap::from_map(&map, params).unwrap();
    assert!(!compact.is_mapped());
    compact.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes.len() as u64, compact.file_bytes().unwrap());
    // Deterministic bytes, and no temporary left behind.
    let again = dir.path().join("d.koalamap");
    CompactMap::from_map(&map, params).unwrap().save(&again).unwrap();
    assert_eq!(std::fs::read(&again).unwrap(), bytes);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);

    let opened = CompactMap::open(&path).unwrap();
    assert!(opened.is_mapped());
    assert_eq!((opened.len(), opened.method, &opened.models), (map.len(), map.method, &map.models));
    assert_eq!((&opened.stats, &opened.calibration), (&map.stats, &map.calibration));
    for (i, k) in map.keypoints.iter().enumerate() {
        let c = opened.keypoint(i);
        assert_eq!(c.member_count, k.member_count);
        for a in 0..2 {
            assert!((c.position_in_world_m[a] - k.position_in_world_m[a]).abs() < 2e-6, "keypoint {i}");
        }
        assert!((c.spread_m - k.spread_m).abs() < 1e-9);
    }
    // The mapped index searches bit for bit as the one in memory, and finds the neighbours.
    let q = queries(&map, 200, 2);
    let bits = |r: &[Vec<Neighbor>]| r.iter().flatten().map(|(i, d)| (*i, d.to_bits())).collect::<Vec<_>>();
    let in_memory = compact.index().search(&q, 20).unwrap();
    let mapped = opened.index().search(&q, 20).unwrap();
    assert_eq!(bits(&mapped), bits(&in_memory));
    let exact = BruteForceIndex::new(&map.descriptors.data, 30).unwrap().search(&q, 20).unwrap();
    let r = recall(&mapped, &exact);
    let all = opened.index().search_nprobe(&q, 20, opened.index().nlist()).unwrap();
    let r_all = recall(&all, &exact);
    eprintln!("compact recall@20: {r:.4} ({} probes), {r_all:.4} (every list)", params.nprobe);
    assert!(r_all > 0.97 && r > 0.9, "{r} {r_all}");
    assert!(!opened.index().has_rows());
    // Small maps pay for the lists' padding to 32 slots (about 16 slots a list, with √n / 2
    // rows a list)...
    let per = bytes.len() as f64 / map.len() as f64;
    assert!(per < 80.0, "{per} bytes a keypoint");
}

#[test]
fn a_sim_keypoint_costs_under_64_bytes_from_a_few_ten_thousand_keypoints_on() {
    // ... which falls as 1 / √n: 16 bytes of position, count and spread, 30 of codes, 4 of
    // the slot's row, and the padding and centroids.
    let map = sim_map(40_000, 5);
    let compact = CompactMap::from_map(&map, compact_ivf_params(map.len())).unwrap();
    let per = compact.file_bytes().unwrap() as f64 / map.len() as f64;
    eprintln!("{per:.1} bytes a keypoint at {} keypoints", map.len());
    assert!(per < 64.0 && per > 50.0, "{per} bytes a keypoint");
}

#[test]
fn any_map_opens_both_formats_and_checks_the_method() {
    let dir = tempfile::tempdir().unwrap();
    let (full, compact) = (dir.path().join("f.koalamap"), dir.path().join("c.koalamap"));
    let map = sim_map(300, 3);
    map.save(&full).unwrap();
    CompactMap::from_map(&map, compact_ivf_params(300)).unwrap().save(&compact).unwrap();
    assert!(matches!(AnyMap::open(&full).unwrap(), AnyMap::Full(m) if *m == map));
    let c = AnyMap::open(&compact).unwrap();
    assert!(matches!(&c, AnyMap::Compact(m) if m.len() == 300));
    assert_eq!((c.method(), c.calibration()), (Method::SegSim3, &map.calibration));
    assert!(matches!(AnyMap::open_for(&compact, Method::SegSim1), Err(LocalizeError::MethodMismatch { .. })));
    // The full loader names a compact map for what it is.
    match Map::load(&compact) {
        Err(LocalizeError::MapFile { reason, .. }) => assert!(reason.contains("compact map"), "{reason}"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(AnyMap::open(&dir.path().join("missing")), Err(LocalizeError::MapFile { .. })));
    // An empty map is a valid compact map that finds nothing.
    let empty = Map {
        keypoints: Vec::new(),
        descriptors: DescriptorSet { kind: DescriptorKind::Sim, data: Vec::new() },
        stats: MapStats { clusters: 0, ..map.stats.clone() },
        ..map
    };
    let path = dir.path().join("e.koalamap");
    CompactMap::from_map(&empty, compact_ivf_params(0)).unwrap().save(&path).unwrap();
    let e = CompactMap::open(&path).unwrap();
    assert!(e.is_empty());
    assert_eq!(e.index().search(&[0.5; 30], 20).unwrap(), vec![Vec::<Neighbor>::new()]);
}

fn open_reason(bytes: &[u8]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.koalamap");
    std::fs::write(&path, bytes).unwrap();
    match CompactMap::open(&path) {
        Err(LocalizeError::MapFile { path: p, reason }) => {
            assert_eq!(p, path);
            reason
        }
        other => panic!("not refused as a map file: {other:?}"),
    }
}

/// The file with its header text replaced by one of the same length and a fresh checksum.
fn rewrite_header(bytes: &[u8], f: impl Fn(&str) -> String) -> Vec<u8> {
    use sha2::{Digest, Sha256};
    let len = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let header = f(std::str::from_utf8(&bytes[20..20 + len]).unwrap());
    assert!(header.len() <= len, "keep the header's length");
    let mut out = bytes[..20].to_vec();
    out.extend_from_slice(format!("{header:len$}").as_bytes());
    out.extend_from_slice(&bytes[20 + len..bytes.len() - 32]);
    let digest = Sha256::digest(&out);
    out.extend_from_slice(&digest);
    out
}

/// The file with `f` applied to its body and a fresh checksum.
fn rewrite_body(bytes: &[u8], f: impl Fn(&mut [u8])) -> Vec<u8> {
    use sha2::{Digest, Sha256};
    let mut out = bytes[..bytes.len() - 32].to_vec();
    f(&mut out);
    let digest = Sha256::digest(&out);
    out.extend_from_slice(&digest);
    out
}

#[test]
fn truncated_flipped_and_forged_compact_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.koalamap");
    let map = sim_map(200, 4);
    let compact = CompactMap::from_map(&map, compact_ivf_params(200)).unwrap();
    compact.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    for cut in (0..120).chain((120..bytes.len()).step_by(97)) {
        let r = open_reason(&bytes[..cut]);
        assert!(r.contains("truncated") || r.contains("magic") || r.contains("header"), "cut {cut}: {r}");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..60 {
        let mut b = bytes.clone();
        let i = rng.random_range(0..b.len());
        b[i] ^= 1 << rng.random_range(0..8);
        open_reason(&b);
    }
    let mut long = bytes.clone();
    long.push(0);
    assert!(open_reason(&long).contains("trailing"));
    // Forged headers with valid checksums.
    // One keypoint fewer: the sections' padding can absorb the size, then the counts disagree.
    let forged = rewrite_header(&bytes, |h| h.replace("\"keypoint_count\":200", "\"keypoint_count\":199"));
    assert!(open_reason(&forged).contains("stats.clusters"), "{}", open_reason(&forged));
    let forged = rewrite_header(&bytes, |h| {
        h.replace("\"keypoint_count\":200", "\"keypoint_count\":199")
            .replace("\"clusters\":200", "\"clusters\":199")
    });
    assert!(open_reason(&forged).contains("index: row 199 is out of range"), "{}", open_reason(&forged));
    let forged = rewrite_header(&bytes, |h| h.replace("\"keypoint_count\":200", "\"keypoint_count\":900"));
    assert!(open_reason(&forged).contains("truncated"), "{}", open_reason(&forged));
    let forged = rewrite_header(&bytes, |h| h.replace("\"clusters\":200", "\"clusters\":2"));
    assert!(open_reason(&forged).contains("stats.clusters"), "{}", open_reason(&forged));
    let forged = rewrite_header(&bytes, |h| h.replace("\"nprobe\":28", "\"nprobe\":99"));
    assert!(open_reason(&forged).contains("index.nprobe"), "{}", open_reason(&forged));
    // Slots naming a row out of range or leaving one out, and a position that is not finite,
    // behind valid checksums.
    let header_len = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let (nlist, slots) = (compact.index().nlist() as u64, compact.index().slots() as u64);
    let (positions, ids) = super::file::test_layout(header_len, 200, 30, nlist, slots);
    let forged = rewrite_body(&bytes, |b| b[ids..ids + 4].copy_from_slice(&200u32.to_le_bytes()));
    assert!(open_reason(&forged).contains("out of range"), "{}", open_reason(&forged));
    let forged = rewrite_body(&bytes, |b| b[ids..ids + 4].copy_from_slice(&u32::MAX.to_le_bytes()));
    assert!(open_reason(&forged).contains("in no list"), "{}", open_reason(&forged));
    // The first list's second row written into its first slot too.
    assert_ne!(&bytes[ids + 4..ids + 8], &u32::MAX.to_le_bytes(), "the first list has two rows");
    let forged = rewrite_body(&bytes, |b| b.copy_within(ids + 4..ids + 8, ids));
    assert!(open_reason(&forged).contains("is in two slots"), "{}", open_reason(&forged));
    let forged =
        rewrite_body(&bytes, |b| b[positions + 12..positions + 16].copy_from_slice(&f32::NAN.to_le_bytes()));
    assert!(open_reason(&forged).contains("keypoint 1: position"), "{}", open_reason(&forged));
}

#[test]
fn a_pq4_compact_map_round_trips_and_an_i8_one_still_opens() {
    let dir = tempfile::tempdir().unwrap();
    let map = sim_map(6000, 6);
    let q = queries(&map, 200, 7);
    let exact = BruteForceIndex::new(&map.descriptors.data, 30).unwrap().search(&q, 20).unwrap();
    let bits = |r: &[Vec<Neighbor>]| r.iter().flatten().map(|(i, d)| (*i, d.to_bits())).collect::<Vec<_>>();
    let base = compact_ivf_params(map.len());
    let mut sizes = Vec::new();
    for codes in [Codes::I8, Codes::Pq4] {
        let path = dir.path().join(format!("{codes:?}.koalamap"));
        let compact = CompactMap::from_map(&map, base.with_codes(codes)).unwrap();
        assert_eq!(compact.index().params().codes, codes);
        compact.save(&path).unwrap();
        let opened = CompactMap::open(&path).unwrap();
        assert_eq!(opened.index().params(), compact.index().params());
        let mapped = opened.index().search(&q, 20).unwrap();
        assert_eq!(bits(&mapped), bits(&compact.index().search(&q, 20).unwrap()), "{codes:?}");
        let r = recall(&mapped, &exact);
        eprintln!("{codes:?} compact recall@20 {r:.4}, {} bytes", compact.file_bytes().unwrap());
        assert!(r > 0.9, "{codes:?}: {r}");
        sizes.push((compact.file_bytes().unwrap(), compact.index().slots() as u64));
    }
    // The codes' kind is in the header, and f32 is not one a compact map has.
    let bytes = std::fs::read(dir.path().join("Pq4.koalamap")).unwrap();
    let forged = rewrite_header(&bytes, |h| h.replace("\"codes\":\"pq4\"", "\"codes\":\"f32\""));
    let r = open_reason(&forged);
    assert!(r.contains("index.codes") || r.contains("trailing bytes"), "{r}");
    // The 4-bit codes add half a byte a component (15 bytes a SIM slot) to the i8 codes, and
    // the codebooks (30 × 16 f32), each section aligned to 64 bytes.
    let (extra, slots) = (sizes[1].0 - sizes[0].0, sizes[0].1);
    assert_eq!(sizes[1].1, slots);
    assert!((15 * slots + 30 * 16 * 4..15 * slots + 30 * 16 * 4 + 128).contains(&extra), "{sizes:?}");
    // A forged pq4 file: a codebook value that is not finite, behind a valid checksum.
    let path = dir.path().join("Pq4.koalamap");
    let bytes = std::fs::read(&path).unwrap();
    let opened = CompactMap::open(&path).unwrap();
    let header_len = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let (nlist, slots) = (opened.index().nlist() as u64, opened.index().slots() as u64);
    let books = super::file::test_pq4_codebooks(header_len, 6000, 30, nlist, slots);
    let forged = rewrite_body(&bytes, |b| b[books..books + 4].copy_from_slice(&f32::NAN.to_le_bytes()));
    assert!(open_reason(&forged).contains("codebook"), "{}", open_reason(&forged));
    // Levels out of order (the table assumes them ascending).
    let forged = rewrite_body(&bytes, |b| b[books..books + 4].copy_from_slice(&1.0f32.to_le_bytes()));
    assert!(open_reason(&forged).contains("out of order"), "{}", open_reason(&forged));
    // A dimension whose section sizes overflow is refused, not a panic (room made in the
    // header by shortening a model's checksum, which is never reached).
    let huge = format!("\"dim\":{}", 1u64 << 61);
    let forged =
        rewrite_header(&bytes, |h| h.replacen(&"ab".repeat(32), "ab", 1).replacen("\"dim\":30", &huge, 1));
    assert!(open_reason(&forged).contains("overflow"), "{}", open_reason(&forged));
}

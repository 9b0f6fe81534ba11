//! A kept chunk checked against the binary that would reuse it.
//!
//! A chunk folder's key names everything its views were made from (the scenario, the region,
//! the models, the chunk size), but not the code that rendered and extracted them: a renderer
//! or an extractor that changes the keypoints without a new chunk format would otherwise be
//! mixed, silently, with chunks of the old one in a build that resumes, or in one assembled
//! from shards made by different binaries. So every chunk a build reads back has its first
//! view rendered again (and the next, while a method's views hold no keypoint), and their
//! keypoints must be the first of the chunk's, bit for bit (a chunk keeps its views'
//! keypoints in view order); once every view of the chunk is rendered, all of them. A change
//! of the code shows in every view that has keypoints, and a view costs a thousandth of a
//! default chunk (1 024 views). Damage to a file is the checksum's job ([`super::chunks`]).

use super::chunks::Chunk;

/// The most views of a chunk rendered again to find keypoints to compare (one at a time
/// while some method's views have none).
pub(super) const MAX_VIEWS: u64 = 16;

/// Where `now`, the keypoints of a chunk's first views rendered again, are not the first of
/// `kept`'s (descriptors of `dim` values), bit for bit, or with `whole` (every view rendered)
/// not all of them: `None` when they are.
pub(super) fn prefix_difference(kept: &Chunk, now: &Chunk, dim: usize, whole: bool) -> Option<String> {
    let n = now.positions.len();
    if whole && (n != kept.positions.len() || now.detected != kept.detected) {
        return Some(format!(
            "all its views give {n} keypoints ({} found) where the chunk holds {} ({} found)",
            now.detected,
            kept.positions.len(),
            kept.detected
        ));
    }
    if n > kept.positions.len() || now.detected > kept.detected {
        return Some(format!(
            "they give {n} keypoints ({} found), more than the chunk's {} ({} found)",
            now.detected,
            kept.positions.len(),
            kept.detected
        ));
    }
    let same_position =
        |a: &[f64; 2], b: &[f64; 2]| a[0].to_bits() == b[0].to_bits() && a[1].to_bits() == b[1].to_bits();
    let same_descriptor = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let rows = kept.descriptors.chunks_exact(dim).zip(now.descriptors.chunks_exact(dim));
    let pairs = kept.positions.iter().zip(&now.positions).zip(rows.map(Some).chain(std::iter::repeat(None)));
    for (i, ((p, q), d)) in pairs.enumerate() {
        if !same_position(p, q) {
            return Some(format!(
                "keypoint {i} lies at ({:.6}, {:.6}) m now, at ({:.6}, {:.6}) m in the chunk",
                q[0], q[1], p[0], p[1]
            ));
        }
        if d.is_none_or(|(a, b)| !same_descriptor(a, b)) {
            return Some(format!("keypoint {i} at ({:.6}, {:.6}) m has another descriptor now", q[0], q[1]));
        }
    }
    None
}

/// The refusal of a chunk whose first `views` views, rendered again, differ: `why`.
pub(super) fn refusal(views: u64, why: &str) -> String {
    format!(
        "was made by another renderer or extractor: its first {views} view(s), rendered again by this \
         koala, differ ({why}). Its key does not name the code, so the chunks of this folder are never \
         mixed with this build's: choose another folder, or remove this one (and bump CHUNK_FORMAT \
         in the change that made the difference)"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(points: &[[f64; 2]], detected: u64) -> Chunk {
        let descriptors = points.iter().flat_map(|p| [p[0] as f32, p[1] as f32, 1.0]).collect();
        Chunk { detected, positions: points.to_vec(), descriptors }
    }

    #[test]
    fn the_first_views_must_give_the_chunks_first_keypoints_bit_for_bit() {
        let kept = chunk(&[[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]], 5);
        assert_eq!(prefix_difference(&kept, &chunk(&[[0.1, 0.2], [0.3, 0.4]], 3), 3, false), None);
        assert_eq!(prefix_difference(&kept, &chunk(&[], 0), 3, false), None);
        assert_eq!(prefix_difference(&kept, &kept, 3, true), None);
        // A position one ulp away.
        let moved = chunk(&[[0.1, f64::from_bits(0.2f64.to_bits() + 1)]], 1);
        let why = prefix_difference(&kept, &moved, 3, false).unwrap();
        assert!(why.contains("keypoint 0 lies at"), "{why}");
        // The same place, another descriptor (-0 against +0 counts).
        let mut other = chunk(&[[0.1, 0.2], [0.3, 0.4]], 2);
        other.descriptors[5] = -0.0;
        other.descriptors[2] = 1.0;
        let mut zero = kept.clone();
        zero.descriptors[5] = 0.0;
        let why = prefix_difference(&zero, &other, 3, false).unwrap();
        assert!(why.contains("keypoint 1") && why.contains("another descriptor"), "{why}");
        // More than the chunk holds, or more found.
        let why = prefix_difference(&chunk(&[[0.1, 0.2]], 1), &kept, 3, false).unwrap();
        assert!(why.contains("more than the chunk's 1"), "{why}");
        assert!(prefix_difference(&chunk(&[[0.1, 0.2]], 1), &chunk(&[[0.1, 0.2]], 2), 3, false).is_some());
        // Every view rendered: a prefix is not enough, the counts must match too.
        let fewer = chunk(&[[0.1, 0.2], [0.3, 0.4]], 5);
        assert_eq!(prefix_difference(&kept, &fewer, 3, false), None);
        let why = prefix_difference(&kept, &fewer, 3, true).unwrap();
        assert!(why.contains("give 2 keypoints") && why.contains("holds 3"), "{why}");
        assert!(
            prefix_difference(&kept, &chunk(&[[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]], 4), 3, true).is_some()
        );
        assert!(refusal(2, "x").contains("first 2 view(s)"));
    }
}

//! Tests of the IVF index.

use super::*;
use crate::geometry::BruteForceIndex;

fn random_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * dim).map(|_| rng.random::<f32>() - 0.5).collect()
}

/// `n` points around `centres` random unit centres: centre + Gaussian-like noise of `sigma`
/// per dimension (sum of uniforms), in random cluster order.
fn clustered(n: usize, dim: usize, centres: usize, sigma: f32, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut c = random_rows(centres, dim, seed ^ 0xc1);
    c.chunks_exact_mut(dim).for_each(normalize);
    let mut out = Vec::with_capacity(n * dim);
    for _ in 0..n {
        let j = rng.random_range(0..centres);
        for d in 0..dim {
            let noise: f32 = (0..4).map(|_| rng.random::<f32>() - 0.5).sum::<f32>() * sigma * 1.73;
            out.push(c[j * dim + d] + noise);
        }
    }
    out
}

fn bits(r: &[Vec<Neighbor>]) -> Vec<(u32, u32)> {
    r.iter().flatten().map(|(i, d)| (*i, d.to_bits())).collect()
}

fn recall(got: &[Vec<Neighbor>], truth: &[Vec<Neighbor>]) -> f64 {
    let mut hits = 0;
    let mut total = 0;
    for (g, t) in got.iter().zip(truth) {
        total += t.len();
        hits += g.iter().filter(|n| t.iter().any(|m| m.0 == n.0)).count();
    }
    hits as f64 / total as f64
}

#[test]
fn all_lists_probed_equals_exact_search_bit_for_bit() {
    for (n, dim, nlist) in [(5000, 30usize, 71), (3000, 128, 40), (777, 13, 777), (50, 30, 200)] {
        let data = random_rows(n, dim, 3);
        let queries = random_rows(41, dim, 4);
        let exact = BruteForceIndex::new(&data, dim).unwrap().search(&queries, 20).unwrap();
        let ivf = IvfIndex::new(&data, dim, IvfParams::new(nlist, nlist)).unwrap();
        assert_eq!(ivf.nlist(), nlist.min(n));
        let got = ivf.search(&queries, 20).unwrap();
        assert_eq!(bits(&got), bits(&exact), "n {n} dim {dim} nlist {nlist}");
        // Every row is in exactly one list.
        let mut all: Vec<u32> = ivf.lists().into_iter().flatten().collect();
        all.sort_unstable();
        assert_eq!(all, (0..n as u32).collect::<Vec<_>>());
    }
}

#[test]
fn ties_and_duplicates_keep_the_lower_index_like_the_exact_index() {
    // Many identical rows spread over lists: the exact order (lowest index first) must hold.
    let mut data = Vec::new();
    for i in 0..400 {
        let row = if i % 3 == 0 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, (i % 7) as f32] };
        data.extend_from_slice(&row);
    }
    let ivf = IvfIndex::new(&data, 3, IvfParams::new(9, 9)).unwrap();
    let exact = BruteForceIndex::new(&data, 3).unwrap();
    let q = [1.0, 0.1, 0.0, 0.0, 1.0, 2.0];
    assert_eq!(bits(&ivf.search(&q, 30).unwrap()), bits(&exact.search(&q, 30).unwrap()));
}

#[test]
fn recall_on_clustered_data_at_the_auto_setting() {
    // The setting Auto uses above its threshold, here on 60 000 rows.
    let (n, dim) = (60_000, 30);
    let data = clustered(n, dim, 400, 0.08, 11);
    let queries = clustered(300, dim, 400, 0.08, 11 ^ 0xfeed);
    let params = crate::geometry::auto_ivf_params(n);
    let ivf = IvfIndex::new(&data, dim, params).unwrap();
    let truth = BruteForceIndex::new(&data, dim).unwrap().search(&queries, 20).unwrap();
    let r = recall(&ivf.search(&queries, 20).unwrap(), &truth);
    eprintln!("clustered recall@20 at {params:?}: {r:.4}");
    assert!(r >= 0.95, "recall {r}");
    // Fewer probes cost recall, so the check above can fail.
    let r1 = recall(&ivf.search_nprobe(&queries, 20, 1).unwrap(), &truth);
    assert!(r1 < r, "nprobe 1: {r1} vs {r}");
}

#[test]
fn identical_for_any_thread_count() {
    let data = clustered(20_000, 30, 50, 0.1, 21);
    let queries = random_rows(70, 30, 22);
    for codes in [Codes::F32, Codes::I8, Codes::Pq4] {
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let ivf = IvfIndex::new(&data, 30, IvfParams::new(150, 8).with_codes(codes)).unwrap();
                let r = ivf.search(&queries, 20).unwrap();
                (ivf.lists(), ivf.centroids().iter().map(|v| v.to_bits()).collect::<Vec<_>>(), bits(&r))
            })
        };
        let one = run(1);
        assert_eq!(one, run(2), "{codes:?}");
        assert_eq!(one, run(3), "{codes:?}");
    }
}

/// Queries scanned together, list by list, get exactly what each gets alone: in batches of
/// every size, for each kind of codes, with and without the f32 rows kept for re-ranking (a
/// compact map's index has none). The queries sit near the data, as a frame's do, so that
/// several probe one list.
#[test]
fn a_batch_of_queries_gets_what_each_query_gets_alone() {
    let dim = 30;
    let data = clustered(20_000, dim, 40, 0.1, 41);
    let queries = clustered(300, dim, 40, 0.1, 41 ^ 0x77);
    for codes in [Codes::F32, Codes::I8, Codes::Pq4] {
        for drop in [false, true] {
            let mut ivf = IvfIndex::new(&data, dim, IvfParams::new(141, 12).with_codes(codes)).unwrap();
            if drop {
                ivf.drop_rows();
            }
            let alone: Vec<Vec<Neighbor>> =
                queries.chunks_exact(dim).flat_map(|q| ivf.search(q, 20).unwrap()).collect();
            for size in [2, 7, 128, 300] {
                let together: Vec<Vec<Neighbor>> =
                    queries.chunks(size * dim).flat_map(|b| ivf.search(b, 20).unwrap()).collect();
                assert_eq!(
                    bits(&together),
                    bits(&alone),
                    "{codes:?}, rows dropped {drop}, batches of {size}"
                );
            }
        }
    }
}

#[test]
fn i8_and_pq4_codes_rerank_to_exact_scores_and_keep_the_recall() {
    let (n, dim) = (30_000, 30);
    let data = clustered(n, dim, 300, 0.08, 31);
    let queries = clustered(200, dim, 300, 0.08, 31 ^ 0xbeef);
    let exact = BruteForceIndex::new(&data, dim).unwrap().search(&queries, 20).unwrap();
    let nlist = 346;
    let flat = IvfIndex::new(&data, dim, IvfParams::new(nlist, 24)).unwrap();
    let r_flat = recall(&flat.search(&queries, 20).unwrap(), &exact);
    for codes in [Codes::I8, Codes::Pq4] {
        let all = IvfIndex::new(&data, dim, IvfParams::new(nlist, nlist).with_codes(codes)).unwrap();
        let got = all.search(&queries, 20).unwrap();
        // Every neighbour returned carries its exact distance, bit for bit: the exact index
        // over that row alone scores it with the same kernel.
        for (g, q) in got.iter().zip(queries.chunks_exact(dim)) {
            for &(id, d) in g {
                let i = id as usize;
                let row = BruteForceIndex::new(&data[i * dim..(i + 1) * dim], dim).unwrap();
                let want = row.search(q, 1).unwrap()[0][0].1;
                assert_eq!(d.to_bits(), want.to_bits(), "{codes:?} row {id}");
            }
        }
        let r_all = recall(&got, &exact);
        assert!(r_all >= 0.99, "{codes:?}, all lists probed: {r_all}");
        let r = recall(&all.search_nprobe(&queries, 20, 24).unwrap(), &exact);
        assert!(r >= r_flat - 0.02, "{codes:?} {r} vs f32 {r_flat} at 24 lists");
        // The same lists as the f32 index: the codes change the scan only.
        assert_eq!(all.lists(), flat.lists());
        // Fewer candidates can only lose neighbours; a pool of k still returns k.
        let few = all.search_candidates(&queries, 20, 24, Some(20)).unwrap();
        assert!(few.iter().all(|g| g.len() == 20));
        assert!(recall(&few, &exact) <= r + 1e-9, "{codes:?}");
    }
}

#[test]
fn codes_are_named_only_when_not_the_default() {
    let flat = serde_json::to_string(&IvfParams::new(10, 2)).unwrap();
    assert!(!flat.contains("codes"), "{flat}");
    let sq8: IvfParams = serde_json::from_str(r#"{"nlist": 10, "nprobe": 2, "codes": "i8"}"#).unwrap();
    assert_eq!(sq8, IvfParams::new(10, 2).with_codes(Codes::I8));
    assert!(serde_json::to_string(&sq8).unwrap().contains(r#""codes":"i8""#));
    assert!(serde_json::from_str::<IvfParams>(r#"{"nlist": 10, "nprobe": 2, "codes": "i4"}"#).is_err());
}

#[test]
fn params_are_validated_naming_the_field() {
    let field = |p: IvfParams| match p.validate() {
        Err(LocalizeError::InvalidParameter { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    assert_eq!(field(IvfParams::new(0, 1)), "index.nlist");
    assert_eq!(field(IvfParams::new(MAX_NLIST + 1, 1)), "index.nlist");
    assert_eq!(field(IvfParams::new(10, 0)), "index.nprobe");
    assert_eq!(field(IvfParams::new(10, 11)), "index.nprobe");
    assert!(IvfParams::new(10, 10).validate().is_ok());
    assert!(IvfIndex::new(&[1.0, 2.0, 3.0], 2, IvfParams::new(1, 1)).is_err());
    assert!(IvfIndex::new(&[1.0, 2.0], 0, IvfParams::new(1, 1)).is_err());
}

#[test]
fn empty_and_degenerate_inputs_do_not_panic() {
    let empty = IvfIndex::new(&[], 30, IvfParams::new(16, 4)).unwrap();
    assert!(empty.is_empty());
    assert_eq!(empty.search(&[0.5; 30], 5).unwrap(), vec![Vec::<Neighbor>::new()]);
    // Zero and non-finite rows normalise to zero and still get indexed.
    let mut data = random_rows(100, 4, 1);
    data[..4].fill(0.0);
    data[4] = f32::NAN;
    let ivf = IvfIndex::new(&data, 4, IvfParams::new(10, 10)).unwrap();
    let r = ivf.search(&[1.0, 0.0, 0.0, 0.0], 100).unwrap();
    assert_eq!(r[0].len(), 100);
    assert!(ivf.search(&[1.0, 0.0, 0.0], 3).is_err());
}

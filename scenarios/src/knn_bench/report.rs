//! The markdown form of a [`KnnReport`].

use super::{KnnReport, Row};

/// The table of `rows`.
pub fn table(rows: &[Row], k: usize) -> String {
    let mut s = format!(
        "| data | N | dim | index | build s | median µs | p95 µs | batch µs/q | speed-up | recall@{k} | top-1 |\n\
         |---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|\n"
    );
    for r in rows {
        let index = match (r.nlist, r.nprobe, r.ef) {
            (Some(l), Some(p), _) => format!("{} {l}/{p}", r.index),
            (_, _, Some(ef)) => format!("{} ef {ef}", r.index),
            _ => r.index.clone(),
        };
        let index = match r.candidates {
            Some(c) => format!("{index} ×{c}"),
            None => index,
        };
        let index = if r.auto { format!("**{index} (auto)**") } else { index };
        s += &format!(
            "| {} | {} | {} | {index} | {:.2} | {:.0} | {:.0} | {:.1} | {:.1}× | {:.3} | {:.3} |\n",
            r.data, r.n, r.dim, r.build_s, r.median_us, r.p95_us, r.batch_us, r.speedup, r.recall, r.top1
        );
    }
    s
}

/// The whole report: heading, how to read it, the table, the notes.
pub fn to_markdown(report: &KnnReport) -> String {
    let mut s = format!(
        "# kNN indexes: build time, query latency, recall@{k}\n\n\
         `{}`\n\n\
         Build on {} threads; latency per query (one query per call) on 1 thread, median and p95 over \
         the queries; batch µs/q: all queries in one call on one thread, per query (a frame's keypoints \
         are searched so). `ivf L/P`: IVF-Flat with L lists, P probed; `ivf-sq8 L/P`: the same lists with i8 codes, \
         the {rerank} best approximate scores re-ranked exactly; `compact-map L/P`: the same index as a \
         compact map keeps it, without f32 rows, re-ranked by the decoded codes; `ivf-pq4 L/P` and `compact-pq4 L/P`: \
         the same lists scanned by 4-bit codes (a table lookup a component), the {pq4_rerank} best re-ranked \
         exactly or by the decoded i8 codes; `×R`: R candidates re-ranked (`--candidates`). `usearch-hnsw-T ef E`: usearch's HNSW \
         over T (f32 or i8) vectors, searched with expansion E. recall@{k}: the mean fraction of the \
         exact {k} nearest (cosine, ties to the lower index) that the index returns; top-1: the \
         fraction of queries whose exact nearest row comes first; speed-up: exact median over this \
         median. The exact index has recall 1 by definition.\n\n",
        report.command,
        report.threads,
        rerank = koala_localize::geometry::rerank_candidates(report.k),
        pq4_rerank = koala_localize::geometry::pq4_rerank_candidates(report.k),
        k = report.k
    );
    s += &table(&report.rows, report.k);
    s += "\n";
    for n in &report.notes {
        s += &format!("- {n}\n");
    }
    s
}

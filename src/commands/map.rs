//! `koala map`: a map from datasets (or `--shard` parts), from the floor model
//! (`--from-floor`), and `map merge`, `map compact` and `map compare`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use koala_localize::{CompactMap, Map, MapConfig, MapSource, compact_ivf_params, compact_nprobe};
use koala_scenarios::from_floor::{
    FloorMapOptions, FloorProgress, build_floor_compacts, build_floor_maps, build_floor_shard,
};
use koala_scenarios::localization::{
    MapOptions, MapSummary, build_map_from_datasets, build_shard, merge_shards,
};
use koala_scenarios::map_compare::compare_maps;
use koala_scenarios::outputs::{check_distinct, check_output};

use super::models::{extractor_options, methods_extractor_options};
use super::progress::StageBar;
use crate::cli::{CompactArgs, CompareArgs, MapArgs, MapCommand, MergeArgs};

fn summary(map: &Map) -> MapSummary {
    MapSummary::of(map)
}

pub fn map(args: &MapArgs, json: bool) -> anyhow::Result<()> {
    match &args.command {
        Some(MapCommand::Merge(merge)) => return map_merge(merge, json),
        Some(MapCommand::Compact(compact)) => return map_compact(compact, json),
        Some(MapCommand::Compare(compare)) => return map_compare(compare, json),
        None => {}
    }
    let out = args.out.as_deref().context("--out is required")?;
    if args.from_floor {
        return map_from_floor(args, out, json);
    }
    let method = match args.method.0.as_slice() {
        [one] => *one,
        several => anyhow::bail!(
            "--method: {} methods given; a map from datasets takes one (several build in one pass \
             only with --from-floor; `koala run --method` maps several from one pass over the frames)",
            several.len()
        ),
    };
    let datasets: Vec<&Path> = args.dataset.iter().map(PathBuf::as_path).collect();
    check_distinct("--dataset", &datasets)?;
    check_output(out, "--out", &datasets)?;
    let bar = StageBar::new(json);
    let options = MapOptions {
        frame_step: args.frame_step,
        outliers: args.outliers.config(),
        extractor: Some(extractor_options(&args.models, method, json)?),
        ..MapOptions::default()
    };
    if let Some(shard) = args.shard {
        let s = build_shard(&args.dataset, method, &options, shard, out, &|s| bar.update(s))?;
        bar.finish();
        if json {
            println!("{}", serde_json::json!({"written": s.written, "kept": s.kept}));
        } else {
            eprintln!(
                "shard {}/{}: {} map parts written, {} kept from before -> {}",
                shard.index,
                shard.count,
                s.written.len(),
                s.kept.len(),
                out.display()
            );
        }
        return Ok(());
    }
    let map = build_map_from_datasets(&args.dataset, method, &options, &|s| bar.update(s))?;
    bar.finish();
    save_map(&map, out, json)
}

/// `koala map --from-floor`: the map of a scenario's floor from rendered views, or with
/// `--shard` one shard's chunks of views into the folder `out`. With several methods, one
/// pass renders the views once for all of them and `out` is the folder of their maps.
fn map_from_floor(args: &MapArgs, out: &Path, json: bool) -> anyhow::Result<()> {
    let methods = args.method.0.as_slice();
    let options = FloorMapOptions {
        region_m: args.region.map(|r| r.0),
        extractor: Some(methods_extractor_options(&args.models, methods, json)?),
        checkpoints: args.checkpoints.clone(),
        views_per_chunk: args.views_per_chunk,
    };
    let scenario = koala_scenarios::load(args.scenario.as_deref().context("--scenario is required")?)?;
    let bar = std::sync::OnceLock::new();
    let last = std::sync::Mutex::new(FloorProgress::default());
    let progress = |p: FloorProgress| {
        if let Ok(mut l) = last.lock()
            && p.done >= l.done
        {
            *l = p;
        }
        let b = bar.get_or_init(|| {
            if p.resumed > 0 && !json {
                eprintln!(
                    "resuming: {} of {} views are in chunks kept from before and are read back; {} views to render",
                    p.resumed,
                    p.total,
                    p.total - p.resumed
                );
            }
            super::progress::Bar::new(json, "floor map views", 16, p.total, "views")
        });
        b.set_progress(p.done, p.kept);
    };
    let finish = || {
        if let Some(b) = bar.get() {
            b.finish();
        }
        let p = *last.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let rendered = p.done - p.kept;
        if rendered > 0 && !json {
            eprintln!(
                "floor tiles: {} drawn for {rendered} views rendered, {:.2} a view",
                p.tiles_drawn,
                p.tiles_drawn as f64 / rendered as f64
            );
        }
    };
    if let Some(shard) = args.shard {
        let s = build_floor_shard(&scenario, methods, &options, shard, out, &progress)?;
        finish();
        if json {
            println!("{}", serde_json::to_string_pretty(&s)?);
        } else {
            eprintln!(
                "floor map shard {}/{}: {} chunks rendered, {} kept from before, of {} -> {}",
                shard.index,
                shard.count,
                s.rendered.len(),
                s.kept.len(),
                s.chunks,
                out.display()
            );
        }
        return Ok(());
    }
    if let Some(dir) = &args.checkpoints {
        check_output(out, "--out", &[dir.as_path()])?;
    }
    // One method: `out` is the map. Several: `out` is their folder, `METHOD.koalamap` each.
    let outs: Vec<PathBuf> = match methods {
        [_] => vec![out.to_owned()],
        _ => methods.iter().map(|m| out.join(format!("{}.koalamap", m.name()))).collect(),
    };
    if methods.len() > 1 {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    }
    if args.compact {
        for o in &outs {
            if let Some(dir) = o.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            }
        }
        let written = build_floor_compacts(&scenario, methods, &options, &outs, &progress)?;
        finish();
        for ((m, o), &method) in written.iter().zip(&outs).zip(methods) {
            if json {
                let v = serde_json::json!({
                    "method": method.name(), "keypoints": m.keypoints, "bytes": m.bytes, "lists": m.lists,
                    "out": o, "source": "floor model",
                });
                println!("{v}");
            } else {
                eprintln!(
                    "compact map {method} from the floor model: {} keypoints, {:.1} MB ({:.1} bytes a keypoint), i8 {} lists -> {}",
                    m.keypoints,
                    m.bytes as f64 / 1e6,
                    m.bytes as f64 / m.keypoints.max(1) as f64,
                    m.lists,
                    o.display()
                );
            }
        }
        return Ok(());
    }
    let maps = build_floor_maps(&scenario, methods, &options, &progress)?;
    finish();
    for (map, o) in maps.iter().zip(&outs) {
        save_map(map, o, json)?;
    }
    Ok(())
}

/// `koala map compare`: two maps' keypoints, side by side.
fn map_compare(args: &CompareArgs, json: bool) -> anyhow::Result<()> {
    if !(args.radius_mm.is_finite() && args.radius_mm > 0.0) {
        anyhow::bail!("--radius-mm: {} is not a finite radius above 0", args.radius_mm);
    }
    let a = Map::load(&args.map)?;
    let b = Map::load(&args.with)?;
    let c = compare_maps(&a, &b, args.radius_mm * 1e-3, args.region.map(|r| r.0));
    if json {
        println!("{}", serde_json::to_string_pretty(&c)?);
    } else {
        let name = |p: &Path| {
            p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
        };
        print!("{}", c.to_markdown([&name(&args.map), &name(&args.with)]));
    }
    Ok(())
}

/// `koala map merge`: every shard's parts into one map.
fn map_merge(args: &MergeArgs, json: bool) -> anyhow::Result<()> {
    check_output(&args.out, "--out", &[args.parts.as_path()])?;
    let bar = StageBar::new(json);
    let map = merge_shards(&args.parts, &MapConfig::default(), &|s| bar.update(s))?;
    bar.finish();
    save_map(&map, &args.out, json)
}

/// How reports name an index's codes.
pub(super) fn codes_name(codes: koala_localize::geometry::Codes) -> &'static str {
    match codes {
        koala_localize::geometry::Codes::F32 => "IVF-Flat",
        koala_localize::geometry::Codes::I8 => "IVF-SQ8",
        koala_localize::geometry::Codes::Pq4 => "IVF-PQ4",
    }
}

/// `koala map compact`: the compact, memory-mappable form of a full map.
fn map_compact(args: &CompactArgs, json: bool) -> anyhow::Result<()> {
    check_output(&args.out, "--out", &[args.map.as_path()])?;
    let map = Map::load(&args.map)?;
    let mut params = compact_ivf_params(map.len());
    if let Some(nlist) = args.nlist {
        params.nlist = nlist;
        params.nprobe = compact_nprobe(nlist);
    }
    if let Some(nprobe) = args.nprobe {
        params.nprobe = nprobe;
    }
    if let Some(codes) = args.codes {
        params.codes = codes.into();
    }
    params.validate().context("--nlist/--nprobe")?;
    let compact =
        CompactMap::from_map(&map, params).with_context(|| format!("compacting {}", args.map.display()))?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    compact.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let bytes = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    let (full, n) = (std::fs::metadata(&args.map).map(|m| m.len()).unwrap_or(0), map.len().max(1) as f64);
    let p = compact.index().params();
    if json {
        let v = serde_json::json!({
            "keypoints": map.len(), "bytes": bytes, "full_bytes": full,
            "bytes_per_keypoint": bytes as f64 / n, "nlist": p.nlist, "nprobe": p.nprobe, "codes": p.codes,
            "out": args.out,
        });
        println!("{v}");
    } else {
        eprintln!(
            "compact map {}: {} keypoints, {:.1} MB ({:.1} bytes a keypoint, full map {:.1}), {} {} lists, {} probed -> {}",
            map.method,
            map.len(),
            bytes as f64 / 1e6,
            bytes as f64 / n,
            full as f64 / n,
            codes_name(p.codes),
            p.nlist,
            p.nprobe,
            args.out.display()
        );
    }
    Ok(())
}

/// Saves a built map and says what it holds (a warning when it has no clusters).
fn save_map(map: &Map, out: &Path, json: bool) -> anyhow::Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    map.save(out).with_context(|| format!("writing {}", out.display()))?;
    let s = summary(map);
    if let MapSource::Floor { region_m, view_step_m, .. } = &map.stats.source {
        if !json {
            eprintln!(
                "map {} from the floor model of [{:.3}, {:.3}] × [{:.3}, {:.3}] m: {} views {:.1} × {:.1} mm apart, \
                 {} keypoints found, {} kept, one member each ({:.1} MB) -> {}",
                s.method,
                region_m[0],
                region_m[2],
                region_m[1],
                region_m[3],
                s.frames,
                1e3 * view_step_m[0],
                1e3 * view_step_m[1],
                s.keypoints,
                s.clusters,
                s.bytes as f64 / 1e6,
                out.display()
            );
        } else {
            println!("{}", serde_json::to_string_pretty(&s)?);
        }
        return Ok(());
    }
    if s.clusters == 0 {
        // Not an error (a tiny test map may be empty on purpose), but never silent.
        eprintln!(
            "warning: {}: the map has no clusters ({} keypoints from {} frames never met the \
             clustering's {} members from different frames): every frame localized against it will fail; \
             map more densely (overlapping lanes, a smaller --frame-step)",
            out.display(),
            s.keypoints,
            s.frames,
            map.config.cluster.min_members
        );
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        eprintln!(
            "map {}: {} frames, {} keypoints -> {} clusters ({:.1} MB) -> {}",
            s.method,
            s.frames,
            s.keypoints,
            s.clusters,
            s.bytes as f64 / 1e6,
            out.display()
        );
    }
    Ok(())
}

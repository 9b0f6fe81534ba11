//! `koala render`: one frame, its masks, or the ideal floor, at a pose.

use std::path::{Path, PathBuf};

use anyhow::Context;
use koala_scenarios::outputs::write_atomic;
use koala_scenarios::still::{StillOptions, render_still};
use koala_synth::rng::mix64;

use crate::cli::RenderArgs;

/// Display colours of the class mask: black, red, green, blue, white.
const CLASS_COLOURS: [[u8; 3]; 5] =
    [[20, 20, 20], [230, 40, 40], [40, 200, 70], [50, 90, 240], [245, 245, 245]];

pub fn run(args: &RenderArgs, json: bool) -> anyhow::Result<()> {
    let scenario = koala_scenarios::load(&args.scenario)?;
    let options = StillOptions { frame: args.frame, labels: args.labels, clean: args.clean, worn: args.worn };
    let frame = render_still(&scenario, args.pose, options).context("rendering the frame")?;
    let (w, h) = (frame.width_px, frame.height_px);
    let mut written = vec![args.out.clone()];
    save_rgb(&args.out, w, h, frame.rgb)?;
    if let (Some(class), Some(ids)) = (frame.class_mask, frame.id_mask) {
        let class_rgb: Vec<u8> = class.iter().flat_map(|&c| CLASS_COLOURS[usize::from(c.min(4))]).collect();
        let id_rgb: Vec<u8> = ids.iter().flat_map(|&id| id_colour(id)).collect();
        let class_path = sibling(&args.out, "class");
        let id_path = sibling(&args.out, "ids");
        save_rgb(&class_path, w, h, class_rgb)?;
        save_rgb(&id_path, w, h, id_rgb)?;
        written.extend([class_path, id_path]);
    }
    if json {
        let out = serde_json::json!({
            "files": written,
            "t_s": frame.t_s,
            "world_from_camera": frame.world_from_camera,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for p in &written {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}

fn id_colour(id: u64) -> [u8; 3] {
    if id == 0 {
        return [0, 0, 0];
    }
    let h = mix64(id);
    [(h & 0xff) as u8 | 0x40, ((h >> 8) & 0xff) as u8 | 0x40, ((h >> 16) & 0xff) as u8 | 0x40]
}

/// `frame.png` → `frame.class.png`.
fn sibling(path: &Path, tag: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "frame".into());
    path.with_file_name(format!("{stem}.{tag}.png"))
}

/// Writes a PNG atomically (a temporary sibling, then a rename).
fn save_rgb(path: &Path, w: u32, h: u32, rgb: Vec<u8>) -> anyhow::Result<()> {
    let img =
        image::RgbImage::from_raw(w, h, rgb).context("frame buffer size does not match its dimensions")?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).context("encoding the PNG")?;
    write_atomic(path, &png)?;
    Ok(())
}

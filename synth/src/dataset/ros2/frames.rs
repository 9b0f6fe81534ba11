//! The second pass over a bag: its frames, decoded, with the poses the open pass kept.

use super::TOPIC_ID_TABLE;
use super::decode::decode_image;
use super::decode::{Msg, Role};
use super::msgs::{self, CompressedImage};
use super::reader::{Ros2RunReader, Scanner};
use crate::dataset::FrameRecord;
use crate::dataset::codec::{self, IdTable};
use crate::error::{Result, SynthError};

/// The label messages of the frame being read (koala's bags write them before its image).
#[derive(Default)]
struct Labels {
    class: Option<(u64, Vec<u8>)>,
    id: Option<(u64, Vec<u8>)>,
    table: Option<(u64, String)>,
}

/// Streams decoded frames out of a second pass over the bag.
pub(crate) struct Ros2Frames<'a> {
    scanner: Option<Result<Scanner>>,
    state: FrameState<'a>,
}

/// Where the second pass is: the next frame, and the labels read for it.
struct FrameState<'a> {
    reader: &'a Ros2RunReader,
    next: usize,
    labels: Labels,
}

impl FrameState<'_> {
    fn frame(&mut self, msg: Msg) -> Result<FrameRecord> {
        let r = self.reader;
        let topic = r.layout.topic(Role::Image);
        let i = self.next as u64;
        let bad = |why: String| SynthError::dataset(&r.path, format!("{topic} message {i}: {why}"));
        let (image, stamp) = decode_image(&msg).map_err(bad)?;
        let poses = *r
            .poses
            .get(self.next)
            .ok_or_else(|| bad("not seen when the bag was opened (did it change?)".into()))?;
        self.next += 1;
        if crate::dataset::ns_to_t(stamp - r.t0_ns.min(stamp)) != poses.t_s {
            return Err(bad("its stamp differs from the open pass's (did the bag change?)".into()));
        }
        let c = &r.meta.calibration;
        if image.format != r.meta.image_format || (image.width, image.height) != (c.width_px, c.height_px) {
            return Err(bad(format!(
                "{:?} {}x{}, the run's first image is {:?} {}x{}",
                image.format, image.width, image.height, r.meta.image_format, c.width_px, c.height_px
            )));
        }
        let at = |l: &mut Option<(u64, Vec<u8>)>| l.take().filter(|(ns, _)| *ns == stamp).map(|(_, b)| b);
        let class_mask = at(&mut self.labels.class)
            .map(|png| {
                codec::decode_class_mask(&png, c.width_px, c.height_px).map_err(|e| bad(e.to_string()))
            })
            .transpose()?;
        let id_png = at(&mut self.labels.id);
        let table = self.labels.table.take().filter(|(ns, _)| *ns == stamp).map(|(_, t)| t);
        let id_mask = match (id_png, table) {
            (Some(png), Some(table)) => {
                let table: IdTable = serde_json::from_str(&table)
                    .map_err(|e| bad(format!("{TOPIC_ID_TABLE}: bad JSON: {e}")))?;
                Some(
                    codec::decode_id_mask(&png, &table, c.width_px, c.height_px)
                        .map_err(|e| bad(e.to_string()))?,
                )
            }
            _ => None,
        };
        Ok(FrameRecord {
            index: poses.index,
            t_s: poses.t_s,
            image,
            world_from_camera_exact: poses.world_from_camera_exact,
            world_from_camera_recorded: poses.world_from_camera_recorded,
            class_mask,
            id_mask,
        })
    }

    fn label(&mut self, msg: Msg) -> Result<()> {
        let topic = self.reader.layout.topic(msg.role);
        let bad = |e: String| {
            SynthError::dataset(&self.reader.path, format!("{topic} seq {}: {e}", msg.header.sequence))
        };
        if msg.role == Role::IdTable {
            let text = msgs::decode_string(&msg.data).map_err(bad)?;
            self.labels.table = Some((msg.header.log_time, text));
            return Ok(());
        }
        let m = CompressedImage::decode(&msg.data).map_err(bad)?;
        if !m.format.contains("png") {
            return Err(bad(format!("format `{}`, expected PNG", m.format)));
        }
        let slot = if msg.role == Role::ClassMask { &mut self.labels.class } else { &mut self.labels.id };
        *slot = Some((m.header.stamp_ns, m.data));
        Ok(())
    }
}

impl Iterator for Ros2Frames<'_> {
    type Item = Result<FrameRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        let scanner = match self.scanner.as_mut()? {
            Ok(s) => s,
            Err(_) => return self.scanner.take().and_then(|s| s.err()).map(Err),
        };
        let state = &mut self.state;
        loop {
            let msg = match scanner.next_msg() {
                None => {
                    self.scanner = None;
                    return (state.next < state.reader.poses.len()).then(|| {
                        Err(SynthError::dataset(
                            &state.reader.path,
                            "the bag ended before its last frame (did it change?)",
                        ))
                    });
                }
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(m)) => m,
            };
            // Only koala's layout has label topics.
            let item = match msg.role {
                Role::Image => Some(state.frame(msg)),
                Role::ClassMask | Role::IdMask | Role::IdTable => state.label(msg).err().map(Err),
                _ => None,
            };
            if let Some(item) = item {
                return Some(item);
            }
        }
    }
}

impl Ros2RunReader {
    /// Streams the frames in order, from a second pass over the bag.
    pub fn frames(&self) -> Ros2Frames<'_> {
        Ros2Frames {
            scanner: Some(Scanner::new(&self.path, self.layout.clone())),
            state: FrameState { reader: self, next: 0, labels: Labels::default() },
        }
    }
}

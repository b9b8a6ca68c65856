//! A recorded sequence as a [`FrameSource`]: frames read one at a time, in order (memory stays
//! flat however long the sequence). Commands are ignored: a recording does not move.

use super::Sequence;
use crate::source::{FrameSource, SourceError, SourceFrame, SourceInfo};

pub struct DatasetSource<'a> {
    seq: &'a Sequence,
    info: SourceInfo,
    next: usize,
}

impl<'a> DatasetSource<'a> {
    pub fn new(seq: &'a Sequence) -> Self {
        DatasetSource {
            info: SourceInfo {
                colour: seq.colour,
                depth_scale: seq.depth_scale,
                description: format!("dataset:{}", seq.root.display()),
            },
            seq,
            next: 0,
        }
    }
}

impl FrameSource for DatasetSource<'_> {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        let Some(meta) = self.seq.frames.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        let f = self
            .seq
            .load(meta, &format!("frame {}", meta.index))
            .map_err(|e| SourceError::Frame(e.to_string()))?;
        Ok(Some(SourceFrame {
            number: f.index,
            stamp: f.t,
            grey: f.grey,
            depth: f.depth,
            world_from_cam: f.world_from_cam,
        }))
    }
}

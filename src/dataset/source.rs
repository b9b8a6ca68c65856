//! A recorded sequence as a [`FrameSource`]: frames read one at a time, in order (memory stays
//! flat however long the sequence). Commands are ignored: a recording does not move.

use super::Sequence;
use crate::source::{FrameSource, SourceError, SourceFrame, SourceInfo};
use std::borrow::Borrow;

/// Over a borrowed (`&Sequence`, replay) or an owned sequence (`Sequence`, live mode's
/// `dataset:DIR` source).
pub struct DatasetSource<S: Borrow<Sequence>> {
    seq: S,
    info: SourceInfo,
    next: usize,
}

impl<S: Borrow<Sequence>> DatasetSource<S> {
    pub fn new(seq: S) -> Self {
        let info = {
            let q: &Sequence = seq.borrow();
            SourceInfo {
                colour: q.colour,
                depth_scale: q.depth_scale,
                description: format!("dataset:{}", q.root.display()),
            }
        };
        DatasetSource { info, seq, next: 0 }
    }
}

impl<S: Borrow<Sequence>> FrameSource for DatasetSource<S> {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        let seq: &Sequence = self.seq.borrow();
        let Some(meta) = seq.frames.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        let f = seq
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

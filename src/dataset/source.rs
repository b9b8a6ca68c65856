//! A recorded sequence as a [`FrameSource`]: frames read one at a time, in order (memory stays
//! flat however long the sequence). Commands are ignored: a recording does not move.
//!
//! [`DatasetSource::looping`] plays the recording again and again (`live servo --source
//! dataset:DIR --loop`: a long run without a camera). Frame numbers and stamps keep increasing
//! across the wrap: lap `L` shows frame `index` as `index + L·N` at `t + L·T`, with `N` the
//! recording's span in frame numbers (last − first + 1) and `T` its time span plus one frame
//! period (the span over the frame-number span, or `1/fps` for a single frame). The wrap itself
//! is one period and one frame number, as between two consecutive frames; a gap inside the
//! recording stays a gap in every lap.

use super::Sequence;
use crate::source::{FrameSource, SourceError, SourceFrame, SourceInfo};
use std::borrow::Borrow;

/// Over a borrowed (`&Sequence`, replay) or an owned sequence (`Sequence`, live mode's
/// `dataset:DIR` source).
pub struct DatasetSource<S: Borrow<Sequence>> {
    seq: S,
    info: SourceInfo,
    next: usize,
    /// `Some(offsets per lap)` when looping.
    lap: Option<Lap>,
}

/// How far one lap moves the frame numbers and stamps, and how many laps were completed.
#[derive(Debug, Clone, Copy)]
struct Lap {
    frames: u64,
    seconds: f64,
    done: u64,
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
        DatasetSource {
            info,
            seq,
            next: 0,
            lap: None,
        }
    }

    /// Play the recording again and again, frame numbers and stamps increasing across the wrap
    /// (see the module's documentation). An empty recording still ends at once.
    pub fn looping(mut self) -> Self {
        let q: &Sequence = self.seq.borrow();
        if let (Some(first), Some(last)) = (q.frames.first(), q.frames.last()) {
            let span_frames = last.index.saturating_sub(first.index);
            let span_t = last.t - first.t;
            let period = if span_frames > 0 && span_t > 0.0 {
                span_t / span_frames as f64
            } else if q.fps.is_finite() && q.fps > 0.0 {
                1.0 / q.fps
            } else {
                1.0 / 30.0
            };
            self.lap = Some(Lap {
                frames: span_frames + 1,
                seconds: span_t.max(0.0) + period,
                done: 0,
            });
            self.info.description.push_str(" (looped)");
        }
        self
    }

    /// Completed laps (0 until the recording wrapped once; always 0 when not looping).
    pub fn laps(&self) -> u64 {
        self.lap.map_or(0, |l| l.done)
    }
}

impl<S: Borrow<Sequence>> FrameSource for DatasetSource<S> {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        let seq: &Sequence = self.seq.borrow();
        if self.next >= seq.frames.len() {
            match self.lap.as_mut() {
                Some(l) if !seq.frames.is_empty() => {
                    l.done += 1;
                    self.next = 0;
                }
                _ => return Ok(None),
            }
        }
        let Some(meta) = seq.frames.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        let f = seq
            .load(meta, &format!("frame {}", meta.index))
            .map_err(|e| SourceError::Frame(e.to_string()))?;
        let (number, stamp) = match self.lap {
            Some(l) if l.done > 0 => (
                f.index.saturating_add(l.done.saturating_mul(l.frames)),
                f.t + l.done as f64 * l.seconds,
            ),
            _ => (f.index, f.t),
        };
        Ok(Some(SourceFrame {
            number,
            stamp,
            grey: f.grey,
            depth: f.depth,
            world_from_cam: f.world_from_cam,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::dataset::SequenceWriter;

    /// Frames 0, 1 and 3 (frame 2 dropped) at 15 fps, each image a different grey level.
    fn recording(dir: &std::path::Path) -> Sequence {
        let k = Intrinsics::new(500.0, 500.0, 2.0, 1.5, 4, 3).unwrap();
        let mut w = SequenceWriter::create(dir, k, 15.0, None).unwrap();
        w.write_target(&[0; 12], &[0.5; 12], None).unwrap();
        for i in [0u64, 1, 3] {
            w.push(
                i,
                i as f64 / 15.0,
                &[10 * i as u8; 12],
                &[0.5; 12],
                None,
                None,
            )
            .unwrap();
        }
        w.finish().unwrap();
        Sequence::open(dir, None).unwrap()
    }

    fn drain(src: &mut dyn FrameSource, max: usize) -> Vec<(u64, f64, u8)> {
        let mut out = Vec::new();
        while out.len() < max {
            match src.next_frame().unwrap() {
                Some(f) => out.push((f.number, f.stamp, f.grey[0])),
                None => break,
            }
        }
        out
    }

    #[test]
    fn a_recording_plays_once_unless_looped() {
        let d = tempfile::tempdir().unwrap();
        let seq = recording(d.path());
        let mut once = DatasetSource::new(&seq);
        let got = drain(&mut once, 100);
        assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [0, 1, 3]);
        assert!(once.next_frame().unwrap().is_none());
        assert_eq!(once.laps(), 0);
    }

    /// Across every wrap: frame numbers and stamps strictly increase, the wrap is one frame
    /// (number + 1, one period later), the recording's own gap stays in every lap, and each lap
    /// shows the same pixels.
    #[test]
    fn a_looped_recording_keeps_numbers_and_stamps_increasing() {
        let d = tempfile::tempdir().unwrap();
        let seq = recording(d.path());
        let mut src = DatasetSource::new(&seq).looping();
        assert!(src.info().description.ends_with("(looped)"));
        let got = drain(&mut src, 10);
        assert_eq!(got.len(), 10, "a looped source does not end");
        // Lap span: 4 frame numbers (0..=3), 4/15 s (the 3/15 s span plus one 1/15 s period).
        let numbers: Vec<u64> = got.iter().map(|g| g.0).collect();
        assert_eq!(numbers, [0, 1, 3, 4, 5, 7, 8, 9, 11, 12]);
        for (n, t, grey) in &got {
            assert!((t - *n as f64 / 15.0).abs() < 1e-12, "frame {n} at {t}");
            assert_eq!(*grey, 10 * (n % 4) as u8, "frame {n}: lap pixels differ");
        }
        for w in got.windows(2) {
            assert!(
                w[1].0 > w[0].0 && w[1].1 > w[0].1,
                "{:?} then {:?}",
                w[0],
                w[1]
            );
        }
        assert_eq!(src.laps(), 3);
    }

    /// One frame looped: one period (1/fps) per lap.
    #[test]
    fn a_single_frame_loops_at_the_recorded_rate() {
        let d = tempfile::tempdir().unwrap();
        let k = Intrinsics::new(500.0, 500.0, 2.0, 1.5, 4, 3).unwrap();
        let mut w = SequenceWriter::create(d.path(), k, 10.0, None).unwrap();
        w.write_target(&[0; 12], &[0.5; 12], None).unwrap();
        w.push(7, 2.0, &[1; 12], &[0.5; 12], None, None).unwrap();
        w.finish().unwrap();
        let seq = Sequence::open(d.path(), None).unwrap();
        let got = drain(&mut DatasetSource::new(&seq).looping(), 3);
        assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [7, 8, 9]);
        for (i, (_, t, _)) in got.iter().enumerate() {
            assert!((t - (2.0 + i as f64 * 0.1)).abs() < 1e-12, "{got:?}");
        }
    }
}

//! rosbag2 recordings (MCAP storage) of `realsense2_camera`'s topics as a sequence.
//!
//! # What is read
//! A bag is a rosbag2 directory (`metadata.yaml`, whose `storage_identifier` must be `mcap`,
//! and the files of `relative_file_paths`) or a single `.mcap` file. Three topics are used
//! (`realsense2_camera`'s names under the prefix `/camera/camera` by default, each renamable):
//! * colour, `PREFIX/color/image_raw`: `sensor_msgs/msg/Image`, `rgb8`, `bgr8` or `mono8`,
//!   converted to grey by OpenCV's `cvtColor` exactly as a colour PNG of a vs3d sequence is
//!   ([`crate::imageio::grey_from_colour`]);
//! * depth, `PREFIX/aligned_depth_to_color/image_raw`: `sensor_msgs/msg/Image`, `16UC1`
//!   (`mono16`) in millimetres or `32FC1` in metres (NaN, ±inf, 0 and negative = no depth),
//!   registered to the colour camera (same size as the colour images);
//! * camera info, `PREFIX/color/camera_info`: `sensor_msgs/msg/CameraInfo`, the first message
//!   gives the intrinsics (`fx = k[0]`, `cx = k[2]`, `fy = k[4]`, `cy = k[5]`). vs3d needs
//!   rectified images: the distortion model must be `plumb_bob` (or empty, `none`) with an
//!   all-zero `d`.
//!
//! Messages must be CDR-encoded (`message_encoding` `cdr`; decoded by [`crate::ros::cdr`]) with the
//! MCAP schema names above. Colour and depth are paired by header stamp (exact equality of `sec`
//! and `nanosec`); the unpaired ones are skipped and counted ([`BagInfo`]). Pair `K` (counted
//! from 0 in stamp order) is frame `K` of the sequence, at `t` = its stamp minus the first
//! pair's. A bag has no target view and no poses.
//!
//! # Reading on demand
//! Opening reads each file's MCAP summary (chunk indexes) and streams every message of the
//! three topics once, chunk by chunk, to validate it (decodes, encodings, sizes) and to record
//! where it is: its file, log time and rank among messages of its topic with that log time.
//! Pixels are read when a frame is loaded, through the summary's index (only the chunks that
//! hold that log time are read), so memory stays flat however long the bag. A file without a
//! summary (an unfinished or truncated recording) is an error.

use super::{frame_err, manifest_err, DatasetError};
use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::ros::cdr::{CameraInfo, Image, Time};
use crate::ros::image as ros_image;
use crate::ros::CameraTopics;
use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, SummaryReadEvent, SummaryReader,
    SummaryReaderOptions,
};
use mcap::Summary;
use serde::Serialize;
use std::collections::HashMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// rosbag2's metadata file of a bag directory.
pub const METADATA: &str = "metadata.yaml";
/// `realsense2_camera`'s default topic prefix: the one of [`crate::ros`].
pub use crate::ros::DEFAULT_PREFIX;
/// Schema names the channels must have.
pub const IMAGE_SCHEMA: &str = "sensor_msgs/msg/Image";
pub const CAMERA_INFO_SCHEMA: &str = "sensor_msgs/msg/CameraInfo";
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";
/// The longest record (an uncompressed chunk, a message) read from a bag: 1 GiB, 40 times a
/// 4K RGB image (25 MB) and far above rosbag2's chunks (768 KiB by default), so a corrupt
/// length allocates at most this much. Chunks can be longer decompressed than the whole file,
/// so the file size is not the bound here.
const MAX_RECORD_BYTES: usize = 1 << 30;

/// The three topics read from a bag: [`crate::ros::CameraTopics`], named by ROS 2's rule
/// ([`crate::ros::names`]) as the live topics are.
pub type BagTopics = CameraTopics;

/// What the bag held, for the replay summary.
#[derive(Debug, Clone, Serialize)]
pub struct BagInfo {
    pub files: Vec<String>,
    pub topics: BagTopics,
    pub colour_encoding: String,
    pub depth_encoding: String,
    pub colour_messages: usize,
    pub depth_messages: usize,
    pub pairs: usize,
    /// Colour messages without a depth message of the same stamp (skipped).
    pub unpaired_colour: usize,
    /// Depth messages without a colour message of the same stamp (skipped).
    pub unpaired_depth: usize,
    /// The camera info's `header.frame_id`.
    pub camera_frame: String,
}

/// Where one message is: file, log time, and rank among its topic's messages with that time.
#[derive(Debug, Clone, Copy)]
struct MsgRef {
    file: usize,
    log_time: u64,
    nth: usize,
}

struct BagFile {
    path: PathBuf,
    size: u64,
    summary: Summary,
}

/// An opened bag: the pairs found and where their messages are.
pub struct Bag {
    files: Vec<BagFile>,
    /// Pair K: colour and depth messages, stamp.
    pairs: Vec<(MsgRef, MsgRef, Time)>,
    pub colour: Intrinsics,
    pub depth_scale: f64,
    pub info: BagInfo,
}

impl std::fmt::Debug for Bag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bag")
            .field("info", &self.info)
            .field("colour", &self.colour)
            .finish_non_exhaustive()
    }
}

/// Is `path` a bag: a directory with `metadata.yaml`, or a file that starts with MCAP's magic
/// (or SQLite's: a rosbag2 `.db3` file, which [`Bag::open`] refuses with how to convert it).
pub fn is_bag(path: &Path) -> bool {
    if path.is_dir() {
        return path.join(METADATA).is_file();
    }
    let mut head = [0u8; 16];
    File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| head.starts_with(MCAP_MAGIC) || head.starts_with(SQLITE_MAGIC))
}

/// The MCAP files of a bag (directory or single file).
fn bag_files(path: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let meta = path.join(METADATA);
    let text = std::fs::read_to_string(&meta)
        .map_err(|e| manifest_err(&meta, format!("cannot read: {e}")))?;
    #[derive(serde::Deserialize)]
    struct Metadata {
        rosbag2_bagfile_information: Information,
    }
    #[derive(serde::Deserialize)]
    struct Information {
        storage_identifier: String,
        #[serde(default)]
        relative_file_paths: Vec<String>,
        #[serde(default)]
        compression_format: String,
        #[serde(default)]
        compression_mode: String,
    }
    let info = serde_norway::from_str::<Metadata>(&text)
        .map_err(|e| manifest_err(&meta, format!("not a rosbag2 metadata file: {e}")))?
        .rosbag2_bagfile_information;
    match info.storage_identifier.as_str() {
        "mcap" => {}
        "sqlite3" => {
            return Err(manifest_err(
                &meta,
                format!(
                    "the bag's storage is sqlite3; vs3d reads only MCAP bags (rosbag2's default \
                     storage since ROS 2 Iron). Convert it with `ros2 bag convert -i {} -o out.yaml`, where \
                     out.yaml holds `output_bags: [{{uri: {}_mcap, storage_id: mcap}}]`",
                    path.display(),
                    path.display()
                ),
            ))
        }
        other => {
            return Err(manifest_err(
                &meta,
                format!("storage '{other}' is not supported: vs3d reads only MCAP bags"),
            ))
        }
    }
    // rosbag2's own compression (whole files or each message's data, `ros2 bag record
    // --compression-mode`) is not MCAP's chunk compression, which is read.
    if !info.compression_format.is_empty()
        || !matches!(info.compression_mode.as_str(), "" | "none" | "NONE")
    {
        return Err(manifest_err(
            &meta,
            format!(
                "rosbag2 compression ({} per {}) is not supported: convert the bag with `ros2 bag \
                 convert` to an uncompressed MCAP bag, or record with MCAP's own chunk \
                 compression instead (`ros2 bag record --storage-preset-profile zstd_fast`)",
                info.compression_format, info.compression_mode
            ),
        ));
    }
    if info.relative_file_paths.is_empty() {
        return Err(manifest_err(&meta, "relative_file_paths lists no file"));
    }
    info.relative_file_paths
        .iter()
        .map(|rel| {
            let p = path.join(rel);
            // Older rosbag2 versions wrote the paths with the bag's directory name in front.
            let alt = Path::new(rel).file_name().map(|n| path.join(n));
            let ok = |q: &Path| crate::inputs::check(q, crate::inputs::Expect::File);
            match alt {
                Some(a) if ok(&p).is_err() && ok(&a).is_ok() => Ok(a),
                _ => ok(&p).map(|()| p.clone()).map_err(|e| {
                    manifest_err(
                        &meta,
                        format!("file '{rel}' of relative_file_paths ({}): {e}", p.display()),
                    )
                }),
            }
        })
        .collect()
}

fn mcap_err(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    manifest_err(path, format!("corrupt MCAP file: {e}"))
}

fn io_err(path: &Path, e: std::io::Error) -> DatasetError {
    manifest_err(path, format!("cannot read: {e}"))
}

/// Open a file, check its magic and read its summary section.
fn open_file(path: &Path) -> Result<BagFile, DatasetError> {
    let mut f = File::open(path).map_err(|e| io_err(path, e))?;
    let size = f.metadata().map_err(|e| io_err(path, e))?.len();
    let mut head = [0u8; 16];
    let n = f.read(&mut head).map_err(|e| io_err(path, e))?;
    if head[..n].starts_with(SQLITE_MAGIC) {
        return Err(manifest_err(
            path,
            "a sqlite3 bag file: vs3d reads only MCAP bags; convert with `ros2 bag convert` \
             (output storage_id: mcap)",
        ));
    }
    if !head[..n].starts_with(MCAP_MAGIC) {
        return Err(manifest_err(
            path,
            "not an MCAP file (no MCAP magic); vs3d reads rosbag2 bags with MCAP storage",
        ));
    }
    // A recording cut short (disk full, killed recorder, truncated copy) lacks the footer and
    // the closing magic.
    let mut tail = [0u8; 8];
    let closed = size >= 2 * MCAP_MAGIC.len() as u64
        && f.seek(SeekFrom::End(-(MCAP_MAGIC.len() as i64)))
            .and_then(|_| f.read_exact(&mut tail))
            .is_ok()
        && tail == MCAP_MAGIC;
    if !closed {
        return Err(manifest_err(
            path,
            "truncated MCAP file: it does not end with MCAP's closing magic (an unfinished or \
             cut recording?); `mcap recover` can rebuild a readable file from it",
        ));
    }
    let limit = usize::try_from(size).unwrap_or(usize::MAX);
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(limit),
    );
    while let Some(ev) = reader.next_event() {
        match ev.map_err(|e| mcap_err(path, e))? {
            SummaryReadEvent::SeekRequest(pos) => {
                let p = f.seek(pos).map_err(|e| io_err(path, e))?;
                reader.notify_seeked(p);
            }
            SummaryReadEvent::ReadRequest(n) => {
                let got = f.read(reader.insert(n)).map_err(|e| io_err(path, e))?;
                reader.notify_read(got);
            }
        }
    }
    let summary = reader.finish().ok_or_else(|| {
        manifest_err(
            path,
            "the MCAP file has no summary section (an unfinished or truncated recording?); \
             `mcap recover` can rebuild it",
        )
    })?;
    Ok(BagFile {
        path: path.to_path_buf(),
        size,
        summary,
    })
}

/// A message callback: channel id, log time, the serialised message; `Ok(false)` stops.
type OnMessage<'a> = dyn FnMut(u16, u64, &[u8]) -> Result<bool, DatasetError> + 'a;

/// Stream the messages of `topics` in `file` (log-time order) into `on_msg`, which returns
/// `false` to stop.
fn each_message(
    file: &BagFile,
    opts: IndexedReaderOptions,
    on_msg: &mut OnMessage<'_>,
) -> Result<(), DatasetError> {
    let path = &file.path;
    let mut f = File::open(path).map_err(|e| io_err(path, e))?;
    let mut reader = IndexedReader::new_with_options(
        &file.summary,
        opts.with_record_length_limit(MAX_RECORD_BYTES),
    )
    .map_err(|e| mcap_err(path, e))?;
    let mut buf = Vec::new();
    while let Some(ev) = reader.next_event() {
        match ev.map_err(|e| mcap_err(path, e))? {
            IndexedReadEvent::ReadChunkRequest { offset, length } => {
                if offset.saturating_add(length as u64) > file.size {
                    return Err(mcap_err(
                        path,
                        format!(
                            "chunk at byte {offset} of {length} bytes ends past the end of the \
                             file ({} bytes)",
                            file.size
                        ),
                    ));
                }
                buf.resize(length, 0);
                f.seek(SeekFrom::Start(offset))
                    .and_then(|_| f.read_exact(&mut buf))
                    .map_err(|e| io_err(path, e))?;
                reader
                    .insert_chunk_record_data(offset, &buf)
                    .map_err(|e| mcap_err(path, e))?;
            }
            IndexedReadEvent::Message { header, data } => {
                if !on_msg(header.channel_id, header.log_time, data)? {
                    break;
                }
            }
        }
    }
    Ok(())
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Colour,
    Depth,
    Info,
}

/// One indexed image message.
struct Entry {
    stamp: Time,
    at: MsgRef,
}

/// The channels of `file` on the three topics, each checked: the expected schema, CDR.
fn channel_roles(
    file: &BagFile,
    topics: &BagTopics,
) -> Result<HashMap<u16, (Role, String)>, DatasetError> {
    let role_of = |topic: &str| {
        if topic == topics.colour {
            Some(Role::Colour)
        } else if topic == topics.depth {
            Some(Role::Depth)
        } else if topic == topics.info {
            Some(Role::Info)
        } else {
            None
        }
    };
    let path = &file.path;
    let mut roles = HashMap::new();
    for ch in file.summary.channels.values() {
        let Some(role) = role_of(&ch.topic) else {
            continue;
        };
        let want = if role == Role::Info {
            CAMERA_INFO_SCHEMA
        } else {
            IMAGE_SCHEMA
        };
        let got = ch.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
        if got != want {
            return Err(manifest_err(
                path,
                format!("topic {} has type '{got}', vs3d needs {want}", ch.topic),
            ));
        }
        if ch.message_encoding != "cdr" {
            return Err(manifest_err(
                path,
                format!(
                    "topic {} is encoded '{}', vs3d reads only 'cdr' (ROS 2) messages",
                    ch.topic, ch.message_encoding
                ),
            ));
        }
        roles.insert(ch.id, (role, ch.topic.clone()));
    }
    Ok(roles)
}

/// What the index pass over a bag gathers: the image messages of each topic, each topic's
/// encoding and size (first image; they must not change), the first camera info.
#[derive(Default)]
struct Scan {
    colour: Vec<Entry>,
    depth: Vec<Entry>,
    /// (encoding, width, height) of colour and depth.
    encodings: [Option<(String, u32, u32)>; 2],
    info: Option<(Intrinsics, String)>,
}

impl Scan {
    /// One message of `role` at `at`; the error is the message's problem.
    fn message(&mut self, role: Role, at: MsgRef, data: &[u8]) -> Result<(), String> {
        if role == Role::Info {
            if self.info.is_none() {
                let ci = CameraInfo::decode(data).map_err(|e| e.to_string())?;
                self.info = Some((intrinsics(&ci)?, ci.header.frame_id.into()));
            }
            return Ok(());
        }
        let img = Image::decode(data).map_err(|e| e.to_string())?;
        let is_depth = role == Role::Depth;
        let Some(bpp) = ros_image::bytes_per_pixel(is_depth, img.encoding) else {
            return Err(ros_image::unsupported(is_depth, img.encoding));
        };
        ros_image::check_layout(&img, bpp)?;
        let slot = &mut self.encodings[is_depth as usize];
        let this = (img.encoding.to_string(), img.width, img.height);
        match slot {
            None => *slot = Some(this),
            Some(first) if *first != this => {
                return Err(format!(
                    "{} {}×{}, the topic's first image was {} {}×{}: the \
                     encoding and size must not change",
                    this.0, this.1, this.2, first.0, first.1, first.2
                ))
            }
            Some(_) => {}
        }
        let e = Entry {
            stamp: img.header.stamp,
            at,
        };
        if is_depth {
            self.depth.push(e)
        } else {
            self.colour.push(e)
        }
        Ok(())
    }
}

/// Colour `ce` and depth `de` (encoding, width, height) against the camera info: same size,
/// depth aligned to colour.
fn check_sizes(
    path: &Path,
    ce: &(String, u32, u32),
    de: &(String, u32, u32),
    colour_k: &Intrinsics,
) -> Result<(), DatasetError> {
    if (ce.1, ce.2) != (colour_k.width, colour_k.height) {
        return Err(manifest_err(
            path,
            format!(
                "colour images are {}×{}, the camera info says {}×{}",
                ce.1, ce.2, colour_k.width, colour_k.height
            ),
        ));
    }
    if (de.1, de.2) != (ce.1, ce.2) {
        return Err(manifest_err(
            path,
            format!(
                "depth images are {}×{}, colour images {}×{}: vs3d needs depth aligned to \
                 the colour camera (realsense2_camera's aligned_depth_to_color topic, \
                 align_depth.enable:=true)",
                de.1, de.2, ce.1, ce.2
            ),
        ));
    }
    Ok(())
}

/// Colour and depth messages paired by exact stamp, in stamp order; a stamp seen twice on one
/// topic pairs once.
fn pair_by_stamp(colour: &[Entry], depth: &[Entry]) -> Vec<(MsgRef, MsgRef, Time)> {
    let mut depth_at: HashMap<Time, usize> = HashMap::new();
    for (j, d) in depth.iter().enumerate() {
        depth_at.entry(d.stamp).or_insert(j);
    }
    let mut used = vec![false; depth.len()];
    let mut pairs = Vec::new();
    for c in colour {
        if let Some(&j) = depth_at.get(&c.stamp) {
            if !used[j] {
                used[j] = true;
                pairs.push((c.at, depth[j].at, c.stamp));
            }
        }
    }
    pairs.sort_by_key(|p| p.2);
    pairs
}

fn describe_topics(files: &[BagFile]) -> String {
    let mut t: Vec<String> = files
        .iter()
        .flat_map(|f| f.summary.channels.values())
        .map(|c| {
            format!(
                "{} ({})",
                c.topic,
                c.schema.as_ref().map_or("no schema", |s| s.name.as_str())
            )
        })
        .collect();
    t.sort();
    t.dedup();
    if t.is_empty() {
        "none".into()
    } else {
        t.join(", ")
    }
}

impl Bag {
    /// Open and index the bag at `path` (see the module doc).
    pub fn open(path: &Path, topics: &BagTopics) -> Result<Bag, DatasetError> {
        let files = bag_files(path)?
            .iter()
            .map(|p| open_file(p))
            .collect::<Result<Vec<_>, _>>()?;
        let mut scan = Scan::default();
        for (fi, file) in files.iter().enumerate() {
            let roles = channel_roles(file, topics)?;
            if roles.is_empty() {
                continue;
            }
            let opts = IndexedReaderOptions::new().include_topics([
                &topics.colour,
                &topics.depth,
                &topics.info,
            ]);
            // Rank of a message among those of its channel with the same log time (they come
            // consecutively in log-time order).
            let mut last: HashMap<u16, (u64, usize)> = HashMap::new();
            each_message(file, opts, &mut |ch, log_time, data| {
                let Some((role, topic)) = roles.get(&ch) else {
                    return Ok(true);
                };
                let slot = last.entry(ch).or_insert((log_time, 0));
                if slot.0 == log_time {
                    slot.1 += 1;
                } else {
                    *slot = (log_time, 1);
                }
                let at = MsgRef {
                    file: fi,
                    log_time,
                    nth: slot.1 - 1,
                };
                let what = format!("{topic} message at log time {log_time} ns");
                scan.message(*role, at, data)
                    .map_err(|msg| frame_err(&what, &file.path, msg))?;
                Ok(true)
            })?;
        }
        let (colour_count, depth_count) = (scan.colour.len(), scan.depth.len());
        let [Some(ce), Some(de)] = scan.encodings else {
            let missing = if scan.colour.is_empty() {
                &topics.colour
            } else {
                &topics.depth
            };
            return Err(manifest_err(
                path,
                format!(
                    "no {IMAGE_SCHEMA} messages on {missing} (topics in the bag: {}); rename \
                     the topics with --bag-prefix or --colour-topic/--depth-topic/--info-topic",
                    describe_topics(&files)
                ),
            ));
        };
        let Some((colour_k, camera_frame)) = scan.info else {
            return Err(manifest_err(
                path,
                format!(
                    "no {CAMERA_INFO_SCHEMA} message on {} (topics in the bag: {}): vs3d needs \
                     the colour camera's intrinsics",
                    topics.info,
                    describe_topics(&files)
                ),
            ));
        };
        check_sizes(path, &ce, &de, &colour_k)?;
        let pairs = pair_by_stamp(&scan.colour, &scan.depth);
        if pairs.is_empty() {
            return Err(manifest_err(
                path,
                format!(
                    "no colour message on {} has a depth message on {} with the same header \
                     stamp ({colour_count} colour, {depth_count} depth messages)",
                    topics.colour, topics.depth
                ),
            ));
        }
        let info = BagInfo {
            files: files.iter().map(|f| f.path.display().to_string()).collect(),
            topics: topics.clone(),
            depth_encoding: de.0.clone(),
            colour_encoding: ce.0,
            colour_messages: colour_count,
            depth_messages: depth_count,
            pairs: pairs.len(),
            unpaired_colour: colour_count - pairs.len(),
            unpaired_depth: depth_count - pairs.len(),
            camera_frame,
        };
        Ok(Bag {
            files,
            pairs,
            colour: colour_k,
            depth_scale: if de.0 == "32FC1" {
                1.0
            } else {
                ros_image::DEPTH_16UC1_SCALE
            },
            info,
        })
    }

    /// Number of colour/depth pairs (frames).
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Pair `k`'s time (s) since the first pair's stamp.
    pub fn t(&self, k: usize) -> f64 {
        (self.pairs[k].2.nanos() - self.pairs[0].2.nanos()) as f64 * 1e-9
    }

    /// The file holding pair `k`'s colour and depth messages.
    pub fn paths(&self, k: usize) -> (&Path, &Path) {
        let (c, d, _) = &self.pairs[k];
        (&self.files[c.file].path, &self.files[d.file].path)
    }

    /// Read one message's bytes.
    fn fetch(&self, at: &MsgRef, topic: &str, what: &str) -> Result<Vec<u8>, DatasetError> {
        let file = &self.files[at.file];
        let opts = IndexedReaderOptions::new()
            .include_topics([topic])
            .starting_at(at.log_time)
            .ending_at(at.log_time);
        let mut seen = 0;
        let mut out = None;
        each_message(file, opts, &mut |_, _, data| {
            if seen == at.nth {
                out = Some(data.to_vec());
                return Ok(false);
            }
            seen += 1;
            Ok(true)
        })?;
        out.ok_or_else(|| {
            frame_err(
                what,
                &file.path,
                format!("{topic} message at log time {} ns is gone", at.log_time),
            )
        })
    }

    /// Pair `k`: the grey image and the depth in metres (`what` names it in errors).
    pub fn load(&self, k: usize, what: &str) -> Result<(Vec<u8>, DepthImage), DatasetError> {
        let Some((c, d, _)) = self.pairs.get(k) else {
            return Err(manifest_err(
                &self.files[0].path,
                format!("{what}: no pair {k} (the bag has {})", self.pairs.len()),
            ));
        };
        let t = &self.info.topics;
        let cbytes = self.fetch(c, &t.colour, what)?;
        let cpath = &self.files[c.file].path;
        let img = Image::decode(&cbytes).map_err(|e| frame_err(what, cpath, e.to_string()))?;
        let (w, h) = (img.width, img.height);
        let bad = |m: String| frame_err(what, cpath, format!("{}: {m}", t.colour));
        let grey = ros_image::grey(&img, &t.colour).map_err(bad)?;
        let dbytes = self.fetch(d, &t.depth, what)?;
        let dpath = &self.files[d.file].path;
        let img = Image::decode(&dbytes).map_err(|e| frame_err(what, dpath, e.to_string()))?;
        let bad = |m: String| frame_err(what, dpath, format!("{}: {m}", t.depth));
        if (img.width, img.height) != (w, h) {
            return Err(bad(format!(
                "depth is {}×{}, colour {w}×{h}",
                img.width, img.height
            )));
        }
        let depth = ros_image::depth(&img).map_err(bad)?;
        Ok((grey, depth))
    }
}

/// The intrinsics of a camera info ([`ros_image::intrinsics`]: rectified images only).
fn intrinsics(ci: &CameraInfo<'_>) -> Result<Intrinsics, String> {
    ros_image::intrinsics(ci.width, ci.height, ci.distortion_model, &ci.d, &ci.k)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CDR (little endian) of an Image / CameraInfo, aligned relative to the body.
    struct Cdr(Vec<u8>);
    impl Cdr {
        fn new() -> Self {
            Cdr(vec![0, 1, 0, 0])
        }
        fn pad(&mut self, n: usize) {
            while !(self.0.len() - 4).is_multiple_of(n) {
                self.0.push(0);
            }
        }
        fn u32(&mut self, v: u32) -> &mut Self {
            self.pad(4);
            self.0.extend(v.to_le_bytes());
            self
        }
        fn f64(&mut self, v: f64) -> &mut Self {
            self.pad(8);
            self.0.extend(v.to_le_bytes());
            self
        }
        fn string(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32 + 1);
            self.0.extend(s.as_bytes());
            self.0.push(0);
            self
        }
        fn header(&mut self, sec: u32) -> &mut Self {
            self.u32(sec).u32(0).string("cam")
        }
    }

    fn image_msg(sec: u32, enc: &str, big: bool, w: u32, h: u32, step: u32, px: &[u8]) -> Vec<u8> {
        let mut c = Cdr::new();
        c.header(sec).u32(h).u32(w).string(enc);
        c.0.push(big as u8);
        c.u32(step).u32(px.len() as u32);
        c.0.extend(px);
        c.0
    }

    fn info_msg(w: u32, h: u32) -> Vec<u8> {
        let mut c = Cdr::new();
        c.header(0).u32(h).u32(w).string("plumb_bob").u32(5);
        for _ in 0..5 {
            c.f64(0.0);
        }
        for v in [50.0, 0.0, 3.5, 0.0, 51.0, 2.5, 0.0, 0.0, 1.0] {
            c.f64(v);
        }
        for _ in 0..21 {
            c.f64(0.0);
        }
        c.u32(0).u32(0).u32(0).u32(0).u32(0).u32(0);
        c.0.push(0);
        c.0
    }

    /// A small bag file written by the `mcap` crate: 8×6 pixels, stamps 0, 1, 2 s; colour mono8
    /// with 2 bytes of padding a row, depth big-endian 16UC1; stamp 2 has no depth (unpaired);
    /// chunks of 300 bytes, so every message is in its own chunk.
    fn small_bag(path: &Path, compression: Option<mcap::Compression>) {
        bag_of(path, compression, 8, 6, 300);
    }

    fn bag_of(path: &Path, compression: Option<mcap::Compression>, w: u32, h: u32, chunk: u64) {
        let f = std::io::BufWriter::new(File::create(path).unwrap());
        let mut wr = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(chunk))
            .create(f)
            .unwrap();
        let img = wr.add_schema(IMAGE_SCHEMA, "ros2msg", b"").unwrap();
        let inf = wr.add_schema(CAMERA_INFO_SCHEMA, "ros2msg", b"").unwrap();
        let t = BagTopics::default();
        let cc = wr
            .add_channel(img, &t.colour, "cdr", &Default::default())
            .unwrap();
        let cd = wr
            .add_channel(img, &t.depth, "cdr", &Default::default())
            .unwrap();
        let ci = wr
            .add_channel(inf, &t.info, "cdr", &Default::default())
            .unwrap();
        let mut put = |ch: u16, sec: u32, data: &[u8]| {
            let hdr = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: sec as u64 * 1_000_000_000,
                publish_time: 0,
            };
            wr.write_to_known_channel(&hdr, data).unwrap();
        };
        put(ci, 0, &info_msg(w, h));
        for sec in 0..3u32 {
            let step = w + 2;
            let grey: Vec<u8> = (0..step * h).map(|i| (i % step + 10 * sec) as u8).collect();
            put(cc, sec, &image_msg(sec, "mono8", false, w, h, step, &grey));
            if sec < 2 {
                let d: Vec<u8> = (0..w * h)
                    .flat_map(|i| (500 + (i % 1000) as u16 + sec as u16).to_be_bytes())
                    .collect();
                put(cd, sec, &image_msg(sec, "16UC1", true, w, h, 2 * w, &d));
            }
        }
        wr.finish().unwrap();
    }

    #[test]
    fn a_small_bag_is_indexed_and_read_on_demand() {
        let dir = tempfile::tempdir().unwrap();
        for (i, c) in [
            None,
            Some(mcap::Compression::Zstd),
            Some(mcap::Compression::Lz4),
        ]
        .into_iter()
        .enumerate()
        {
            let p = dir.path().join(format!("b{i}.mcap"));
            small_bag(&p, c);
            assert!(is_bag(&p));
            let bag = Bag::open(&p, &BagTopics::default()).unwrap();
            assert_eq!(bag.len(), 2);
            assert_eq!((bag.info.unpaired_colour, bag.info.unpaired_depth), (1, 0));
            assert_eq!(
                (bag.colour.fx, bag.colour.cy, bag.colour.width),
                (50.0, 2.5, 8)
            );
            assert_eq!(bag.t(1), 1.0);
            // Load out of order: pixels come from the right messages.
            for k in [1usize, 0] {
                let (grey, depth) = bag.load(k, "test").unwrap();
                assert_eq!(grey.len(), 48);
                // The step's 2 padding bytes a row are dropped: each row is 0..8 (+10 k).
                let row: Vec<u8> = (0..8).map(|x| x + 10 * k as u8).collect();
                assert!(grey.chunks(8).all(|r| r == row));
                assert_eq!(depth.data[0], ((500 + k) as f64 * 0.001) as f32);
                assert_eq!(depth.data[47], ((547 + k) as f64 * 0.001) as f32);
            }
            assert!(bag.load(2, "test").is_err());
        }
    }

    #[test]
    fn chunks_longer_decompressed_than_the_file_are_read() {
        // 640×480 patterned frames in one zstd chunk: the file is far smaller than the chunk.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.mcap");
        bag_of(&p, Some(mcap::Compression::Zstd), 640, 480, 1 << 24);
        let size = std::fs::metadata(&p).unwrap().len();
        assert!(size < 640 * 480, "{size} bytes");
        let bag = Bag::open(&p, &BagTopics::default()).unwrap();
        let (grey, depth) = bag.load(1, "test").unwrap();
        assert_eq!((grey.len(), depth.data.len()), (640 * 480, 640 * 480));
        assert_eq!(depth.data[999], (1500.0f64 * 0.001) as f32);
    }

    #[test]
    fn corrupt_bags_are_errors_never_panics() {
        use proptest::prelude::*;
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.mcap");
        small_bag(&good, Some(mcap::Compression::Zstd));
        let bytes = std::fs::read(&good).unwrap();
        let bad = dir.path().join("bad.mcap");
        let n = bytes.len();
        let opened = std::cell::Cell::new(0);
        let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig::with_cases(300));
        runner
            .run(
                &(
                    proptest::collection::vec((0..n, any::<u8>()), 1..4),
                    proptest::option::weighted(0.2, 8..n),
                ),
                |(flips, keep)| {
                    let mut b = bytes.clone();
                    for (i, v) in flips {
                        b[i] = v;
                    }
                    if let Some(k) = keep {
                        b.truncate(k);
                    }
                    std::fs::write(&bad, &b).unwrap();
                    if let Ok(bag) = Bag::open(&bad, &BagTopics::default()) {
                        opened.set(opened.get() + 1);
                        for k in 0..bag.len() {
                            let _ = bag.load(k, "test");
                        }
                    }
                    Ok(())
                },
            )
            .unwrap();
        // Some mutations leave a readable bag (a flipped pixel), so loading is exercised too.
        assert!(opened.get() > 0);
    }

    #[test]
    fn topics_follow_the_prefix() {
        let t = BagTopics::under("/cam/");
        assert_eq!(t.colour, "/cam/color/image_raw");
        assert_eq!(t.depth, "/cam/aligned_depth_to_color/image_raw");
        assert_eq!(t.info, "/cam/color/camera_info");
        assert_eq!(
            BagTopics::default().info,
            "/camera/camera/color/camera_info"
        );
    }

    #[test]
    fn only_rectified_camera_infos_are_accepted() {
        let mut ci = CameraInfo {
            header: crate::ros::cdr::Header {
                stamp: Time { sec: 0, nanosec: 0 },
                frame_id: "",
            },
            height: 480,
            width: 640,
            distortion_model: "plumb_bob",
            d: vec![0.0; 5],
            k: [600.0, 0.0, 320.0, 0.0, 601.0, 240.0, 0.0, 0.0, 1.0],
            r: [0.0; 9],
            p: [0.0; 12],
            binning_x: 0,
            binning_y: 0,
            roi: Default::default(),
        };
        let k = intrinsics(&ci).unwrap();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (600.0, 601.0, 320.0, 240.0));
        ci.distortion_model = "";
        ci.d.clear();
        assert!(intrinsics(&ci).is_ok());
        ci.d = vec![0.1, 0.0, 0.0, 0.0, 0.0];
        assert!(intrinsics(&ci).unwrap_err().contains("rectified"));
        ci.d = vec![0.0; 8];
        ci.distortion_model = "rational_polynomial";
        assert!(intrinsics(&ci).unwrap_err().contains("rational_polynomial"));
        ci.distortion_model = "plumb_bob";
        ci.k[0] = 0.0;
        assert!(intrinsics(&ci).is_err());
    }
}

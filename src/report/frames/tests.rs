//! Tests of the key frames and videos: colours where the overlay puts them, atomic files,
//! clear errors, no panic on odd input.

use super::overlay::{ascii_text, clip_polygon, clip_segment, Pt};
use super::*;
use crate::imageio::encode_png;
use crate::imageio::ImageError;
use crate::report::clip::Rect;
use opencv::core::{self, Mat};
use opencv::prelude::*;
use opencv::videoio;
use std::path::Path;

const W: u32 = 640;
const H: u32 = 480;

fn gradient(w: u32, h: u32) -> Vec<u8> {
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (40 + (x * 150 / w) + (y * 50 / h)) as u8))
        .collect()
}

struct Scene {
    grey: Vec<u8>,
    tracked: Vec<(u64, f64, f64)>,
    target: Vec<(u64, f64, f64)>,
    dropped: Vec<(f64, f64)>,
    swept: Vec<PixelEllipse>,
}

/// A 6 × 5 grid of features whose targets are a shrunk, shifted copy; frame `k` of `n`
/// moves the current features part of the way.
fn scene(k: usize, n: usize) -> Scene {
    let s = k as f64 / n.max(1) as f64;
    let mut tracked = Vec::new();
    let mut target = Vec::new();
    for i in 0..6 {
        for j in 0..5 {
            let id = (i * 5 + j) as u64;
            let (tu, tv) = (250.0 + 28.0 * i as f64, 170.0 + 28.0 * j as f64);
            let (u0, v0) = (
                90.0 + 60.0 * i as f64 + 8.0 * j as f64,
                110.0 + 55.0 * j as f64 - 6.0 * i as f64,
            );
            tracked.push((id, u0 + s * (tu - u0), v0 + s * (tv - v0)));
            target.push((id, tu, tv));
        }
    }
    let swept = (0..8)
        .map(|i| PixelEllipse {
            u: 260.0 + 12.0 * i as f64,
            v: 235.0 - 5.0 * i as f64,
            ru: 230.0 - 12.0 * i as f64,
            rv: 170.0 - 8.0 * i as f64,
        })
        .collect();
    Scene {
        grey: gradient(W, H),
        tracked,
        target,
        dropped: vec![(520.0, 90.0), (600.0, 400.0)],
        swept,
    }
}

fn overlay<'a>(s: &'a Scene, caption: &'a str) -> Overlay<'a> {
    Overlay {
        grey: &s.grey,
        width: W,
        height: H,
        stride: W,
        tracked: &s.tracked,
        target: &s.target,
        dropped: &s.dropped,
        reacquired: &[],
        current_ellipse: Some(PixelEllipse {
            u: 250.0,
            v: 225.0,
            ru: 215.0,
            rv: 165.0,
        }),
        target_ellipse: Some(PixelEllipse {
            u: 320.0,
            v: 226.0,
            ru: 110.0,
            rv: 85.0,
        }),
        swept: &s.swept,
        caption,
    }
}

fn dir_names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn bgr(img: &[u8], u: usize, v: usize) -> [u8; 3] {
    let i = (v * W as usize + u) * 3;
    [img[i], img[i + 1], img[i + 2]]
}

#[test]
fn keyframe_png_round_trip_and_colours() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(0, 1);
    let o = overlay(&s, "t = 3.20 s  ‖e‖ = 0.1234 m  n = 37  phase 2");
    let path = dir.path().join("key.png");
    write_keyframe(&path, &o).unwrap();
    assert_eq!(
        dir_names(dir.path()),
        vec!["key.png"],
        "temporary file left behind"
    );
    let (g, w, h) = crate::imageio::read_grey(&path).unwrap();
    assert_eq!((w, h, g.len()), (W, H, (W * H) as usize));
    if let Some(out) = std::env::var_os("VS3D_FRAMES_DEMO_DIR") {
        std::fs::copy(&path, Path::new(&out).join("keyframe.png")).unwrap();
    }

    let img = render_overlay(&o).unwrap();
    assert_eq!(img.len(), (W * H * 3) as usize);
    // A tracked feature is a cyan dot.
    let (_, u, v) = s.tracked[7];
    let [b, g, r] = bgr(&img, u.round() as usize, v.round() as usize);
    assert!(b > 200 && g > 150 && r < 60, "dot colour {:?}", [b, g, r]);
    // Inside the swept region, away from any marker: orange tint over the grey.
    let grey = s.grey[(380 * W + 300) as usize];
    let [b, g, r] = bgr(&img, 300, 380);
    assert!(
        r > b + 40 && r >= grey && b < grey,
        "swept tint {:?} over {grey}",
        [b, g, r]
    );
    // Outside every ellipse and box: the grey image.
    let grey = s.grey[(20 * W + 630) as usize];
    assert_eq!(bgr(&img, 630, 20), [grey; 3]);
    // The caption box is dark, with light text.
    let boxed = (10..30)
        .flat_map(|v| (10..200).map(move |u| (u, v)))
        .map(|(u, v)| bgr(&img, u, v)[1]);
    let (lo, hi) = boxed.fold((255, 0), |(lo, hi), x| (lo.min(x), hi.max(x)));
    assert!(lo < 40 && hi > 180, "caption box range {lo}..{hi}");
}

fn bare<'a>(grey: &'a [u8], swept: &'a [PixelEllipse]) -> Overlay<'a> {
    Overlay {
        grey,
        width: W,
        height: H,
        stride: W,
        tracked: &[],
        target: &[],
        dropped: &[],
        reacquired: &[],
        current_ellipse: None,
        target_ellipse: None,
        swept,
        caption: "",
    }
}

#[test]
fn swept_overlaps_do_not_darken() {
    let grey = vec![128u8; (W * H) as usize];
    let one = [PixelEllipse {
        u: 320.0,
        v: 240.0,
        ru: 100.0,
        rv: 80.0,
    }];
    let many = [one[0]; 5];
    let a = render_overlay(&bare(&grey, &one)).unwrap();
    let b = render_overlay(&bare(&grey, &many)).unwrap();
    assert_eq!(bgr(&a, 320, 240), bgr(&b, 320, 240));
    assert_ne!(bgr(&a, 320, 240), [128; 3]);
    assert_eq!(bgr(&a, 10, 10), [128; 3]);
}

#[test]
fn colour_png_reads_as_grey() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(0, 1);
    let bgr_img = render_overlay(&overlay(&s, "colour")).unwrap();
    let m = Mat::new_rows_cols_with_bytes::<core::Vec3b>(H as i32, W as i32, &bgr_img).unwrap();
    let path = dir.path().join("colour.png");
    std::fs::write(&path, encode_png(&m, "t").unwrap()).unwrap();
    let (g, w, h) = crate::imageio::read_grey(&path).unwrap();
    assert_eq!((w, h, g.len()), (W, H, (W * H) as usize));
    // Plain background keeps its grey level through BGR -> grey.
    assert_eq!(g[(20 * W + 630) as usize], s.grey[(20 * W + 630) as usize]);
}

#[test]
fn video_is_written_and_renamed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.avi");
    let mut sink = VideoSink::create(&path, 10.0, W, H).unwrap();
    for k in 0..10 {
        let s = scene(k, 9);
        let cap = format!(
            "t = {:.2} s  ‖e‖ = {:.4} m  n = 30  phase 2",
            k as f64 * 0.1,
            0.2 * (1.0 - k as f64 / 9.0)
        );
        sink.push(&overlay(&s, &cap)).unwrap();
    }
    assert_eq!(sink.frames(), 10);
    // A frame of the wrong size is refused.
    let small = vec![0u8; 100];
    let bad = Overlay {
        grey: &small,
        width: 10,
        height: 10,
        stride: 10,
        tracked: &[],
        target: &[],
        dropped: &[],
        reacquired: &[],
        current_ellipse: None,
        target_ellipse: None,
        swept: &[],
        caption: "",
    };
    assert!(sink.push(&bad).is_err());
    assert_eq!(
        dir_names(dir.path()).len(),
        1,
        "one temporary while writing"
    );
    assert!(!path.exists());
    sink.finish().unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    assert!(len > 10_000, "video is {len} bytes");
    assert_eq!(dir_names(dir.path()), vec!["run.avi"]);
    let head = std::fs::read(&path).unwrap();
    assert_eq!(&head[0..4], b"RIFF");
    assert_eq!(&head[8..12], b"AVI ");
    // Decode it back: 10 frames of the right size.
    let mut cap =
        videoio::VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_ANY).unwrap();
    assert!(cap.is_opened().unwrap());
    let mut frame = Mat::default();
    let mut n = 0;
    while cap.read(&mut frame).unwrap() {
        assert_eq!(
            (frame.cols(), frame.rows(), frame.channels()),
            (W as i32, H as i32, 3)
        );
        if n == 5 {
            if let Some(out) = std::env::var_os("VS3D_FRAMES_DEMO_DIR") {
                std::fs::write(
                    Path::new(&out).join("video_frame5.png"),
                    encode_png(&frame, "t").unwrap(),
                )
                .unwrap();
            }
        }
        n += 1;
    }
    assert_eq!(n, 10);
}

#[test]
fn unfinished_video_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.avi");
    {
        let mut sink = VideoSink::create(&path, 25.0, W, H).unwrap();
        let s = scene(0, 1);
        sink.push(&overlay(&s, "x")).unwrap();
    }
    assert!(
        dir_names(dir.path()).is_empty(),
        "{:?}",
        dir_names(dir.path())
    );
    // No frames at all: an error, and no file.
    let empty = dir.path().join("empty.avi");
    let sink = VideoSink::create(&empty, 25.0, 64, 48).unwrap();
    assert!(sink.finish().is_err());
    assert!(dir_names(dir.path()).is_empty());
}

#[test]
fn video_writer_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no/such/folder/run.avi");
    let e = VideoSink::create(&path, 10.0, W, H).unwrap_err();
    assert!(e.to_string().contains("cannot open"), "{e}");
    assert!(VideoSink::create(&dir.path().join("a.avi"), f64::NAN, W, H).is_err());
    assert!(VideoSink::create(&dir.path().join("a.avi"), 10.0, 0, H).is_err());
}

#[test]
fn keyframe_into_missing_folder_is_an_io_error() {
    let dir = tempfile::tempdir().unwrap();
    // Writing into a missing folder.
    let s = scene(0, 1);
    assert!(matches!(
        write_keyframe(&dir.path().join("no/key.png"), &overlay(&s, "")),
        Err(ReportError::Image(ImageError::Io { .. }))
    ));
}

#[test]
fn bad_inputs_are_errors_and_odd_geometry_is_skipped() {
    let s = scene(0, 1);
    let o = overlay(&s, "");
    assert!(render_overlay(&Overlay { stride: W - 1, ..o }).is_err());
    assert!(render_overlay(&Overlay {
        grey: &s.grey[..s.grey.len() - 1],
        ..o
    })
    .is_err());
    assert!(render_overlay(&Overlay { width: 0, ..o }).is_err());
    assert!(render_overlay(&Overlay {
        width: MAX_DRAW_SIDE + 1,
        stride: MAX_DRAW_SIDE + 1,
        ..o
    })
    .is_err());
    // Padded rows: stride > width, last row short.
    let (w, h, stride) = (100u32, 50u32, 128u32);
    let padded = vec![90u8; (stride * (h - 1) + w) as usize];
    let p = Overlay {
        grey: &padded,
        width: w,
        height: h,
        stride,
        ..o
    };
    assert_eq!(render_overlay(&p).unwrap().len(), (w * h * 3) as usize);

    let cap = "\u{1F600} ω·λ ‖e‖ ≤ 1e-3\ttab\u{7}\n\nsecond line — very long ".repeat(8);
    let nan = f64::NAN;
    let inf = f64::INFINITY;
    let tracked = [
        (1, nan, 10.0),
        (2, inf, -inf),
        (3, 1e300, -1e300),
        (4, 100.0, 100.0),
    ];
    let target = [
        (1, 10.0, 10.0),
        (2, 1e12, 5.0),
        (3, 20.0, 20.0),
        (4, -1e9, 3e9),
    ];
    let dropped = [(nan, nan), (1e40, 0.0), (-5.0, -5.0)];
    let swept = [
        PixelEllipse {
            u: nan,
            v: 0.0,
            ru: 10.0,
            rv: 10.0,
        },
        PixelEllipse {
            u: 320.0,
            v: 240.0,
            ru: 1e9,
            rv: 1e9,
        },
        PixelEllipse {
            u: 1e7,
            v: 240.0,
            ru: 1e7 - 100.0,
            rv: 3e6,
        },
        PixelEllipse {
            u: 320.0,
            v: 240.0,
            ru: -5.0,
            rv: 10.0,
        },
        PixelEllipse {
            u: 320.0,
            v: 240.0,
            ru: 0.0,
            rv: 0.0,
        },
    ];
    let weird = Overlay {
        tracked: &tracked,
        target: &target,
        dropped: &dropped,
        swept: &swept,
        reacquired: &[],
        current_ellipse: Some(PixelEllipse {
            u: -1e15,
            v: 1e15,
            ru: 1e16,
            rv: 1e16,
        }),
        target_ellipse: Some(PixelEllipse {
            u: inf,
            v: 0.0,
            ru: 1.0,
            rv: 1.0,
        }),
        caption: &cap,
        ..o
    };
    assert_eq!(render_overlay(&weird).unwrap().len(), (W * H * 3) as usize);
    if let Some(out) = std::env::var_os("VS3D_FRAMES_DEMO_DIR") {
        write_keyframe(&Path::new(&out).join("weird.png"), &weird).unwrap();
    }
    // Tiny image: no legend room, still fine.
    let tiny = vec![0u8; 4];
    let t = Overlay {
        grey: &tiny,
        width: 2,
        height: 2,
        stride: 2,
        ..weird
    };
    assert_eq!(render_overlay(&t).unwrap().len(), 12);
}

#[test]
fn clipping_skips_non_finite_and_far_geometry() {
    let c = Rect {
        x0: 0.0,
        x1: 10.0,
        y0: 0.0,
        y1: 10.0,
    };
    assert_eq!(
        clip_segment(&c, Pt::new(-5.0, 5.0), Pt::new(15.0, 5.0)),
        Some((Pt::new(0.0, 5.0), Pt::new(10.0, 5.0)))
    );
    assert_eq!(
        clip_segment(&c, Pt::new(f64::NAN, 5.0), Pt::new(5.0, 5.0)),
        None
    );
    assert_eq!(
        clip_segment(&c, Pt::new(1.0, 1.0), Pt::new(f64::INFINITY, 5.0)),
        None
    );
    let big = [
        Pt::new(-100.0, -100.0),
        Pt::new(100.0, -100.0),
        Pt::new(100.0, 100.0),
        Pt::new(-100.0, 100.0),
    ];
    let clipped = clip_polygon(&c, &big);
    assert_eq!(clipped.len(), 4);
    assert!(clipped.iter().all(|p| c.contains((p.x, p.y))));
    let away = [
        Pt::new(20.0, 20.0),
        Pt::new(30.0, 20.0),
        Pt::new(30.0, 30.0),
    ];
    assert!(clip_polygon(&c, &away).is_empty());
}

#[test]
fn captions_become_ascii() {
    assert_eq!(
        ascii_text("t = 3.20 s  ‖e‖ = 0.1234 m  n = 37  phase 2"),
        "t = 3.20 s  |e| = 0.1234 m  n = 37  phase 2"
    );
    assert_eq!(ascii_text("−1 ≤ ω\t✓"), "-1 <= w ?");
    assert!(ascii_text("\u{1F600}é").is_ascii());
}

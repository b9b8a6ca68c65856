//! The end of a live run: the final zero twist, `live.csv` committed (or kept as
//! `live.csv.partial`), the recording finished, `live.json`, the text summary and the exit
//! code.

use super::driver::{FrameLoop, LoopEnd};

use super::error::{chain, Context, LiveError};
use super::options::{ServoEnd, ServoOptions};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// What the robot output says at the end: the final zero's result, the watchdog's, and the
/// counts.
struct OutputEnd {
    stop: Result<(), String>,
    watchdog_fired: bool,
    watchdog_final_ms: f64,
    delivered: u64,
    watchdog_zeros: u64,
    send_failures: u64,
}

/// The last message is a zero twist, whatever happened; then the watchdog stops.
fn stop_output(
    out: &crate::robot::watchdog::SharedOutput,
    dog: crate::robot::Watchdog,
) -> OutputEnd {
    let (last_stamp, last_frame) = out
        .lock()
        .ok()
        .and_then(|o| o.last().map(|m| (m.stamp, m.frame)))
        .unwrap_or((0.0, 0));
    let stop = match out.lock() {
        Ok(mut o) => o.stop(last_stamp, last_frame).map_err(|e| chain(&e)),
        Err(_) => Err("robot output lock poisoned".to_string()),
    };
    let watchdog_fired = dog.fired();
    let watchdog_final_ms = dog.timeout().as_secs_f64() * 1e3;
    drop(dog);
    let (delivered, watchdog_zeros, send_failures) = out
        .lock()
        .map(|o| (o.delivered(), o.watchdog_zeros(), o.failed()))
        .unwrap_or((0, 0, 0));
    OutputEnd {
        stop,
        watchdog_fired,
        watchdog_final_ms,
        delivered,
        watchdog_zeros,
        send_failures,
    }
}

/// `live.csv` (complete) or `live.csv.partial`, and the recording (`complete: false` with the
/// reason when the run stopped); the recording's manifest path.
fn commit_files(
    opts: &ServoOptions,
    csv: Option<crate::dataset::replay::RowCsv>,
    recorder: Option<crate::dataset::SequenceWriter>,
    stamps: (f64, f64),
    stop_reason: &Option<String>,
) -> Result<Option<String>, LiveError> {
    if let Some(f) = csv {
        let f = f.finish().ctx(|| "live.csv".into())?;
        if stop_reason.is_none() {
            f.commit().plain()?;
        } else if let Some(d) = &opts.out {
            f.commit_as(&d.join("live.csv.partial")).plain()?;
        }
    }
    let Some(mut w) = recorder else {
        return Ok(None);
    };
    // The source's frame rate, from the stamps (a 15 fps camera is recorded as 15).
    if let Some(fps) = crate::dataset::fps_from_span(w.frames_written(), stamps.1 - stamps.0) {
        w.set_fps(fps);
    }
    let m = match stop_reason {
        None => w.finish().plain()?,
        Some(r) => w.finish_incomplete(r).plain()?,
    };
    Ok(Some(m.display().to_string()))
}

/// Finish the run `end` observed by `lp`: everything above, then the summary (written to
/// `live.json` with `--out`) and the exit code.
pub(super) fn finish(
    opts: &ServoOptions,
    mut lp: FrameLoop,
    end: LoopEnd,
) -> Result<ServoEnd, LiveError> {
    let LoopEnd { end, tracker } = end;
    let dog = lp.o.dog;
    let output = stop_output(&lp.o.out, dog);
    let interrupted = crate::robot::signals::received();
    // `--frames N` reached is a complete run, not a stop.
    let stop_reason = match interrupted {
        Some(i) => Some(format!(
            "interrupted ({})",
            crate::robot::signals::signal_name(i.signal)
        )),
        None => end.stop_reason.clone().filter(|_| !lp.frames_done),
    };
    let complete = stop_reason.is_none();
    let recording = commit_files(opts, lp.o.csv, lp.o.recorder, lp.stamps, &stop_reason)?;
    lp.latencies.sort_by(|a, b| a.total_cmp(b));
    let cfg = &lp.o.cfg;
    let l = &lp.latencies;
    let summary = serde_json::json!({
        "source": opts.source.spec, "target": opts.target.display().to_string(), "robot": opts.robot,
        "frame_id": if opts.hand_eye.is_some() { "ee" } else { "camera" },
        "frames": end.frames, "commands_sent": output.delivered, "commands_from_frames": lp.sent,
        "watchdog_zeros": output.watchdog_zeros, "send_failures": output.send_failures,
        "complete": complete, "stop_reason": stop_reason,
        "interrupted": interrupted.map(|i| crate::robot::signals::signal_name(i.signal)),
        "watchdog_fired": output.watchdog_fired,
        "watchdog_ms": output.watchdog_final_ms, "watchdog_auto": opts.watchdog_ms.is_none(),
        "watchdog_warning": lp.watchdog_warning,
        "frame_period_ms": lp.period.median().map(|p| p.as_secs_f64() * 1e3),
        "matching": lp.o.matching, "initial_match_error": lp.o.first_error,
        "drops": tracker.book.drops, "reacquisition": tracker.stats,
        "holding_frames": end.holding_frames, "holding_time_s": end.holding_time,
        "latency_ms": {"p50": percentile(l, 0.5), "p99": percentile(l, 0.99), "max": l.last().copied().unwrap_or(0.0)},
        "wall_time_s": lp.o.t_start.elapsed().as_secs_f64(),
        "max_linear_m_s": cfg.saturation.max_linear, "max_angular_deg_s": opts.max_angular_deg,
        "lambda": cfg.law.gain.max(), "law": cfg.law,
        "fov_blend_s": opts.fov_blend,
        "recording": recording,
    });
    if let Some(d) = &opts.out {
        crate::report::write_json(&d.join("live.json"), &summary).plain()?;
    }
    let code = match interrupted {
        Some(i) => i.exit_code(),
        None if complete || lp.quit_from_view => 0,
        None => 3,
    };
    Ok(ServoEnd {
        summary,
        code,
        final_zero_error: output.stop.err(),
    })
}

/// The summary as text, as `simulate` and `replay` print theirs.
pub fn summary_text(s: &serde_json::Value) -> String {
    let f = |k: &str| s[k].as_f64().unwrap_or(0.0);
    let u = |k: &str| s[k].as_u64().unwrap_or(0);
    let mut t = String::new();
    let outcome = if s["complete"].as_bool() == Some(true) {
        "complete".to_string()
    } else {
        format!(
            "stopped: {}",
            s["stop_reason"].as_str().unwrap_or("unknown")
        )
    };
    t.push_str(&format!("run:              {outcome}\n"));
    if let Some(e) = s["initial_match_error"].as_str() {
        t.push_str(&format!(
            "first frame:      did not match the target (held, zero twist): {e}\n"
        ));
    }
    t.push_str(&format!(
        "frames:           {} from {}, {:.1} s wall time\n",
        u("frames"),
        s["source"].as_str().unwrap_or(""),
        f("wall_time_s")
    ));
    t.push_str(&format!(
        "robot:            {} ({} frame): {} commands sent ({} from frames, {} watchdog zeros, the final zero){}\n",
        s["robot"].as_str().unwrap_or(""),
        s["frame_id"].as_str().unwrap_or(""),
        u("commands_sent"),
        u("commands_from_frames"),
        u("watchdog_zeros"),
        match u("send_failures") {
            0 => String::new(),
            n => format!(", {n} sends failed"),
        }
    ));
    t.push_str(&format!(
        "limits:           {:.3} m/s, {:.1} deg/s, lambda {}\n",
        f("max_linear_m_s"),
        f("max_angular_deg_s"),
        f("lambda")
    ));
    t.push_str(&format!(
        "watchdog:         {:.0} ms{}{}\n",
        f("watchdog_ms"),
        if s["watchdog_auto"].as_bool() == Some(true) {
            match s["frame_period_ms"].as_f64() {
                Some(p) => format!(" (automatic: frame period {p:.1} ms)"),
                None => " (automatic)".into(),
            }
        } else {
            String::new()
        },
        if s["watchdog_fired"].as_bool() == Some(true) {
            ", fired"
        } else {
            ""
        }
    ));
    if let Some(w) = s["watchdog_warning"].as_str() {
        t.push_str(&format!("warning:          {w}\n"));
    }
    t.push_str(&format!(
        "holding:          {} frames, {:.2} s\n",
        u("holding_frames"),
        f("holding_time_s")
    ));
    let l = &s["latency_ms"];
    t.push_str(&format!(
        "latency:          p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (frame in → command out)\n",
        l["p50"].as_f64().unwrap_or(0.0),
        l["p99"].as_f64().unwrap_or(0.0),
        l["max"].as_f64().unwrap_or(0.0)
    ));
    if let Some(r) = s["recording"].as_str() {
        t.push_str(&format!("recording:        {r}\n"));
    }
    t.truncate(t.trim_end().len());
    t
}

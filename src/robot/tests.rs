use super::*;
use crate::geometry::Rigid;
use nalgebra::{Matrix3, Vector3};
use std::time::Duration;

fn twist(v: [f64; 3], w: [f64; 3]) -> Twist {
    Twist {
        v: Vector3::from(v),
        w: Vector3::from(w),
    }
}

fn output(sat: Saturation) -> (SafeOutput, MemorySink) {
    let mem = MemorySink::default();
    (SafeOutput::new(Box::new(mem.clone()), sat, None), mem)
}

#[test]
fn commands_are_saturated_numbered_and_end_with_a_zero_twist() {
    let sat = Saturation::new(0.1, 0.5).unwrap();
    let (mut out, mem) = output(sat);
    // Within the limits: unchanged.
    let a = out
        .command(
            0.0,
            0,
            OutputState::Tracking,
            &twist([0.01, 0.0, 0.0], [0.0, 0.1, 0.0]),
        )
        .unwrap();
    assert_eq!(a.twist, [0.01, 0.0, 0.0, 0.0, 0.1, 0.0]);
    // 2× over the linear limit: every component scaled by 1/2 (direction kept).
    let b = out
        .command(
            0.033,
            1,
            OutputState::Tracking,
            &twist([0.2, 0.0, 0.0], [0.0, 0.2, 0.0]),
        )
        .unwrap();
    assert!((b.twist[0] - 0.1).abs() < 1e-15 && (b.twist[4] - 0.1).abs() < 1e-15);
    // Holding sends zero whatever the law said.
    let c = out
        .command(
            0.066,
            2,
            OutputState::Holding,
            &twist([0.05, 0.0, 0.0], [0.0; 3]),
        )
        .unwrap();
    assert!(c.is_zero() && c.state == OutputState::Holding);
    // Non-finite: a zero goes out, and the caller hears about it.
    let e = out.command(
        0.1,
        3,
        OutputState::Tracking,
        &twist([f64::NAN, 0.0, 0.0], [0.0; 3]),
    );
    assert!(e.is_err());
    drop(out);
    let m = mem.messages.lock().unwrap();
    assert_eq!(m.len(), 5, "4 commands and the final zero from Drop");
    assert!(m[3].is_zero());
    assert!(m.windows(2).all(|w| w[1].seq == w[0].seq + 1) && m[0].seq == 0);
    assert!(m.iter().all(|x| x.twist.iter().all(|c| c.is_finite())));
    let last = m.last().unwrap();
    assert!(last.is_zero() && last.state == OutputState::Stopped && last.frame == 3);
}

#[test]
fn stop_is_final_and_idempotent() {
    let (mut out, mem) = output(Saturation::default());
    out.command(0.0, 7, OutputState::Tracking, &twist([0.01; 3], [0.0; 3]))
        .unwrap();
    out.stop(0.5, 8).unwrap();
    out.stop(0.6, 9).unwrap();
    assert!(out
        .command(0.7, 10, OutputState::Tracking, &twist([0.01; 3], [0.0; 3]))
        .is_err());
    drop(out);
    let m = mem.messages.lock().unwrap();
    assert_eq!(m.len(), 2);
    assert_eq!(
        (m[1].state, m[1].frame, m[1].is_zero()),
        (OutputState::Stopped, 8, true)
    );
}

#[test]
fn the_json_message_has_the_documented_fields() {
    let (mut out, _mem) = output(Saturation::default());
    let m = out
        .command(
            1.25,
            42,
            OutputState::Reacquired,
            &twist([0.01, -0.02, 0.0], [0.0, 0.0, 0.1]),
        )
        .unwrap();
    let v: serde_json::Value = serde_json::from_str(&m.to_json()).unwrap();
    assert_eq!(v["version"], 1);
    assert_eq!(v["seq"], 0);
    assert_eq!(v["stamp"], 1.25);
    assert_eq!(v["frame"], 42);
    assert_eq!(v["frame_id"], "camera");
    assert_eq!(v["state"], "reacquired");
    assert_eq!(v["twist"].as_array().unwrap().len(), 6);
    assert_eq!(v["twist"][1], -0.02);
    assert_eq!(v.as_object().unwrap().len(), 7);
    assert!(!m.to_json().contains('\n'));
}

#[test]
fn hand_eye_commands_go_out_in_the_end_effector_frame_saturated_there() {
    let mem = MemorySink::default();
    let ee_from_cam = Rigid::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 0.5));
    let sat = Saturation::new(0.05, 1.0).unwrap();
    let mut out = SafeOutput::new(Box::new(mem.clone()), sat, Some(ee_from_cam));
    assert_eq!(out.frame_id(), FrameId::EndEffector);
    // ω = 0.2 rad/s about x at 0.5 m: v_e = p × ω = (0, 0.1, 0) m/s, twice the limit.
    let m = out
        .command(
            0.0,
            0,
            OutputState::Tracking,
            &twist([0.0; 3], [0.2, 0.0, 0.0]),
        )
        .unwrap();
    assert!((m.twist[1] - 0.05).abs() < 1e-12, "{:?}", m.twist);
    assert!((m.twist[3] - 0.1).abs() < 1e-12, "{:?}", m.twist);
    let v: serde_json::Value = serde_json::from_str(&m.to_json()).unwrap();
    assert_eq!(v["frame_id"], "ee");
}

#[test]
fn a_failing_sink_is_an_error_not_a_panic() {
    let mem = MemorySink {
        fail_after: Some(1),
        ..MemorySink::default()
    };
    let mut out = SafeOutput::new(Box::new(mem.clone()), Saturation::default(), None);
    out.command(0.0, 0, OutputState::Tracking, &twist([0.01; 3], [0.0; 3]))
        .unwrap();
    let e = out
        .command(0.1, 1, OutputState::Tracking, &twist([0.01; 3], [0.0; 3]))
        .unwrap_err();
    assert!(e.to_string().contains("injected failure"), "{e}");
}

/// Bad specs are refused while parsing, before any socket exists. (The multicast and broadcast
/// refusals are not exercised here: tests use 127.0.0.0/8 addresses only.)
#[test]
fn sink_specs_are_checked() {
    assert_eq!(open_sink("none").unwrap().describe(), "none");
    assert_eq!(open_sink("stdout").unwrap().describe(), "stdout");
    // Each refusal says what is wrong with that spec (every SinkError starts with "robot
    // output SPEC", so the whole message is compared).
    for (bad, want) in [
        (
            "tcp:127.0.0.1:9",
            "unknown robot output: use none, stdout or udp:HOST:PORT (e.g. udp:127.0.0.1:9000)"
                .to_string(),
        ),
        (
            "udp:",
            "cannot resolve \"\" as HOST:PORT: invalid socket address".to_string(),
        ),
        (
            "udp:127.0.0.1",
            "cannot resolve \"127.0.0.1\" as HOST:PORT: invalid socket address".to_string(),
        ),
        (
            "udp:127.0.0.1:0",
            "127.0.0.1:0: port 0 is not a port a robot listens on: give the robot driver's port (e.g. udp:127.0.0.1:9000)".to_string(),
        ),
    ] {
        let e = open_sink(bad)
            .err()
            .unwrap_or_else(|| panic!("{bad} accepted"));
        assert!(
            matches!(&e, SinkError::Spec { spec, .. } if spec == bad),
            "{bad}: {e:?}"
        );
        assert_eq!(e.to_string(), format!("robot output {bad:?}: {want}"), "{bad}");
    }
}

/// The UDP sink on a real loopback socket: one datagram per message, in order, the last one a
/// zero twist. Bounded: one receiver, a 2 s read timeout, 4 datagrams.
#[test]
fn udp_sink_sends_json_datagrams_on_loopback() {
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let port = rx.local_addr().unwrap().port();
    let sink = open_sink(&format!("udp:127.0.0.1:{port}")).unwrap();
    assert_eq!(sink.describe(), format!("udp:127.0.0.1:{port}"));
    let mut out = SafeOutput::new(sink, Saturation::default(), None);
    for i in 0..3 {
        out.command(
            i as f64 / 30.0,
            i,
            OutputState::Tracking,
            &twist([0.01, 0.0, 0.0], [0.0; 3]),
        )
        .unwrap();
    }
    drop(out);
    let mut buf = [0u8; 2048];
    let mut got = Vec::new();
    for _ in 0..4 {
        let (n, from) = rx.recv_from(&mut buf).expect("datagram within 2 s");
        assert!(from.ip().is_loopback());
        let v: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
        got.push(v);
    }
    assert_eq!(
        got.iter()
            .map(|v| v["seq"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        vec![0, 1, 2, 3]
    );
    assert_eq!(got[3]["state"], "stopped");
    assert!(got[3]["twist"]
        .as_array()
        .unwrap()
        .iter()
        .all(|x| x.as_f64() == Some(0.0)));
}

/// The watchdog zeroes a moving robot when frames stop coming, and leaves it alone while they
/// come.
#[test]
fn watchdog_sends_a_zero_twist_when_frames_stop() {
    let mem = MemorySink::default();
    let out: watchdog::SharedOutput = std::sync::Arc::new(std::sync::Mutex::new(SafeOutput::new(
        Box::new(mem.clone()),
        Saturation::default(),
        None,
    )));
    let dog = Watchdog::start(out.clone(), Duration::from_millis(50));
    // Fresh frames every 10 ms: no intervention.
    for i in 0..10 {
        dog.feed();
        out.lock()
            .unwrap()
            .command(
                i as f64,
                i,
                OutputState::Tracking,
                &twist([0.01, 0.0, 0.0], [0.0; 3]),
            )
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!dog.fired());
    // Then nothing: within a few periods the last command is a watchdog zero.
    let t0 = std::time::Instant::now();
    while !dog.fired() && t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(dog.fired(), "the watchdog did not fire within 2 s");
    drop(dog);
    let m = mem.messages.lock().unwrap();
    let last = m.last().unwrap();
    assert!(
        last.is_zero() && last.state == OutputState::Watchdog,
        "{last:?}"
    );
    // Exactly one watchdog zero (it does not repeat while the robot stands).
    assert_eq!(
        m.iter()
            .filter(|x| x.state == OutputState::Watchdog)
            .count(),
        1
    );
}

/// Fails exactly one send (the `fail_at`-th, from 0), like a transient network error.
#[derive(Clone, Default)]
struct FlakySink {
    messages: std::sync::Arc<std::sync::Mutex<Vec<TwistMessage>>>,
    calls: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    fail_at: usize,
}

impl TwistSink for FlakySink {
    fn send(&mut self, msg: &TwistMessage) -> Result<(), SinkError> {
        let n = self.calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        if n == self.fail_at {
            return Err(SinkError::Io {
                sink: "flaky".into(),
                source: std::io::Error::other("transient failure"),
            });
        }
        self.messages.lock().unwrap().push(*msg);
        Ok(())
    }
    fn describe(&self) -> String {
        "flaky".into()
    }
}

/// A command the link refuses: the final zero twist is tried at once (and gets through a
/// transient failure), the output stops, and every message is counted.
#[test]
fn a_failed_command_is_followed_by_the_final_zero_at_once() {
    let sink = FlakySink {
        fail_at: 2,
        ..FlakySink::default()
    };
    let mut out = SafeOutput::new(
        Box::new(sink.clone()),
        Saturation::new(0.1, 0.5).unwrap(),
        None,
    );
    let go = twist([0.01, 0.0, 0.0], [0.0; 3]);
    out.command(0.0, 0, OutputState::Tracking, &go).unwrap();
    out.zero(0.01, 0, OutputState::Watchdog).unwrap();
    assert!(out.command(0.033, 1, OutputState::Tracking, &go).is_err());
    assert!(out.is_stopped());
    let got = sink.messages.lock().unwrap().clone();
    assert_eq!(got.len(), 3, "{got:?}");
    let last = got.last().unwrap();
    assert!(
        last.is_zero() && last.state == OutputState::Stopped,
        "{last:?}"
    );
    // Refused afterwards; the counters say what happened.
    assert!(out.command(0.066, 2, OutputState::Tracking, &go).is_err());
    assert_eq!(
        (out.delivered(), out.watchdog_zeros(), out.failed()),
        (3, 1, 1)
    );
    drop(out);
    assert_eq!(
        sink.messages.lock().unwrap().len(),
        3,
        "no second final zero"
    );
}

//! The sinks: `none`, `stdout` (JSON lines), `udp:HOST:PORT` (a JSON datagram per message),
//! and an in-memory one for tests.

use super::{SinkError, TwistMessage, TwistSink};
use std::io::Write;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::{Arc, Mutex};

/// `--robot SPEC`: `none`, `stdout` or `udp:HOST:PORT`.
pub fn open_sink(spec: &str) -> Result<Box<dyn TwistSink>, SinkError> {
    let bad = |msg: String| SinkError::Spec {
        spec: spec.to_string(),
        msg,
    };
    match spec {
        "none" => Ok(Box::new(NullSink)),
        "stdout" => Ok(Box::new(StdoutSink::new(std::io::stdout()))),
        _ => match spec.strip_prefix("udp:") {
            Some(addr) => Ok(Box::new(UdpSink::connect(addr)?)),
            None => Err(bad(
                "unknown robot output: use none, stdout or udp:HOST:PORT (e.g. udp:127.0.0.1:9000)"
                    .into(),
            )),
        },
    }
}

/// Dry run: commands are checked and numbered, and go nowhere.
pub struct NullSink;

impl TwistSink for NullSink {
    fn send(&mut self, _msg: &TwistMessage) -> Result<(), SinkError> {
        Ok(())
    }
    fn describe(&self) -> String {
        "none".into()
    }
}

/// One JSON line per message, flushed at once (a pipe to a robot driver sees each command
/// when it is made).
pub struct StdoutSink<W: Write + Send> {
    out: W,
}

impl<W: Write + Send> StdoutSink<W> {
    pub fn new(out: W) -> Self {
        StdoutSink { out }
    }
}

impl<W: Write + Send> TwistSink for StdoutSink<W> {
    fn send(&mut self, msg: &TwistMessage) -> Result<(), SinkError> {
        let io = |source| SinkError::Io {
            sink: "stdout".into(),
            source,
        };
        writeln!(self.out, "{}", msg.to_json()).map_err(io)?;
        self.out.flush().map_err(io)
    }
    fn describe(&self) -> String {
        "stdout".into()
    }
}

/// One JSON datagram per message to `HOST:PORT`, from an ephemeral local port. Multicast and
/// broadcast destinations are refused: a velocity stream goes to one robot.
pub struct UdpSink {
    socket: UdpSocket,
    dest: SocketAddr,
}

impl UdpSink {
    pub fn connect(addr: &str) -> Result<Self, SinkError> {
        let spec = format!("udp:{addr}");
        let bad = |msg: String| SinkError::Spec {
            spec: spec.clone(),
            msg,
        };
        let dest = addr
            .to_socket_addrs()
            .map_err(|e| bad(format!("cannot resolve {addr:?} as HOST:PORT: {e}")))?
            .next()
            .ok_or_else(|| bad(format!("{addr:?} resolves to no address")))?;
        let refused = match dest.ip() {
            std::net::IpAddr::V4(ip) => ip.is_multicast() || ip.is_broadcast(),
            std::net::IpAddr::V6(ip) => ip.is_multicast(),
        };
        if refused || dest.port() == 0 {
            return Err(bad(format!(
                "{dest} is not a single robot's address (multicast, broadcast or port 0)"
            )));
        }
        let local: SocketAddr = if dest.is_ipv4() {
            "0.0.0.0:0".parse().expect("literal")
        } else {
            "[::]:0".parse().expect("literal")
        };
        let socket = UdpSocket::bind(local).map_err(|source| SinkError::Io {
            sink: spec.clone(),
            source,
        })?;
        Ok(UdpSink { socket, dest })
    }
}

impl TwistSink for UdpSink {
    fn send(&mut self, msg: &TwistMessage) -> Result<(), SinkError> {
        self.socket
            .send_to(msg.to_json().as_bytes(), self.dest)
            .map(|_| ())
            .map_err(|source| SinkError::Io {
                sink: self.describe(),
                source,
            })
    }
    fn describe(&self) -> String {
        format!("udp:{}", self.dest)
    }
}

/// Keeps every message (shared, so a test can read them while the sink is owned elsewhere).
#[derive(Clone, Default)]
pub struct MemorySink {
    pub messages: Arc<Mutex<Vec<TwistMessage>>>,
    /// Fail every send after this many (to test error paths).
    pub fail_after: Option<usize>,
}

impl TwistSink for MemorySink {
    fn send(&mut self, msg: &TwistMessage) -> Result<(), SinkError> {
        let mut m = self.messages.lock().expect("memory sink lock");
        if self.fail_after.is_some_and(|n| m.len() >= n) {
            return Err(SinkError::Io {
                sink: "memory".into(),
                source: std::io::Error::other("injected failure"),
            });
        }
        m.push(*msg);
        Ok(())
    }
    fn describe(&self) -> String {
        "memory".into()
    }
}

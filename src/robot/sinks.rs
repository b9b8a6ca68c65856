//! The sinks: `none`, `stdout` (JSON lines), `udp:HOST:PORT` (a JSON datagram per message),
//! and an in-memory one for tests.

use super::{SinkError, TwistMessage, TwistSink};
use std::io::Write;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::{Arc, Mutex};

/// `--robot SPEC` with `ros2:TOPIC` on ROS 2 domain `ros_domain` (feature `ros2`:
/// [`super::ros2::Ros2TwistSink`], `header.frame_id` `camera` or `ee`); any other spec as
/// [`open_sink`].
pub fn open_sink_in_domain(spec: &str, ros_domain: u32) -> Result<Box<dyn TwistSink>, SinkError> {
    let Some(topic) = spec.strip_prefix("ros2:") else {
        return open_sink(spec);
    };
    #[cfg(feature = "ros2")]
    {
        let sink = super::ros2::Ros2TwistSink::open(topic, ros_domain, "camera", "ee")?;
        Ok(Box::new(sink))
    }
    #[cfg(not(feature = "ros2"))]
    {
        let _ = (topic, ros_domain);
        Err(SinkError::Spec {
            spec: spec.to_string(),
            msg: "this vs3d was built without ROS 2; run `scripts/setup --ros2`, then `cargo build --release --features ros2`".into(),
        })
    }
}

/// `--robot SPEC`: `none`, `stdout` or `udp:HOST:PORT` (`ros2:TOPIC`: [`open_sink_in_domain`]).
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

/// Why `ip` cannot be one robot's address: the unspecified address (`0.0.0.0`, `::`: "any
/// interface", which Linux delivers to this machine and other systems refuse), the limited
/// broadcast address, or a multicast group; `None` for a unicast address.
fn not_one_robot(ip: std::net::IpAddr) -> Option<&'static str> {
    match ip {
        _ if ip.is_unspecified() => Some("the unspecified address (any interface)"),
        _ if ip.is_multicast() => Some("a multicast address"),
        std::net::IpAddr::V4(v4) if v4.is_broadcast() => Some("the broadcast address"),
        _ => None,
    }
}

/// One JSON datagram per message to `HOST:PORT`, from an ephemeral local port. Unspecified,
/// multicast and broadcast destinations are refused: a velocity stream goes to one robot.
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
        // The check is on the address as the kernel would use it (an IPv4-mapped IPv6 address
        // is its IPv4 address). Nothing has been sent anywhere yet.
        if let Some(why) = not_one_robot(dest.ip().to_canonical()) {
            return Err(bad(format!(
                "{dest} is {why}, not a single robot's address: give the robot's own address (udp:ROBOT_HOST:PORT, or udp:127.0.0.1:9000 for a driver on this machine)"
            )));
        }
        if dest.port() == 0 {
            return Err(bad(format!(
                "{dest}: port 0 is not a port a robot listens on: give the robot driver's port (e.g. udp:127.0.0.1:9000)"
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Loopback robots are accepted as single addresses and port 0 is refused. The refusals
    /// of unspecified, broadcast and multicast addresses (`not_one_robot`) are not exercised
    /// here: tests use 127.0.0.0/8 addresses only.
    #[test]
    fn loopback_robots_are_single_addresses_and_port_0_is_refused() {
        let msg = |spec: &str| match open_sink(spec) {
            Ok(_) => panic!("{spec} accepted"),
            Err(e) => e.to_string(),
        };
        assert!(msg("udp:127.0.0.1:0").contains("port 0 is not a port a robot listens on"));
        assert_eq!(not_one_robot("127.0.0.2".parse().unwrap()), None);
        assert_eq!(not_one_robot("::1".parse().unwrap()), None);
    }
}

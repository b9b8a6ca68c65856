//! The `--view` window of `live servo`, in a child process of its own.
//!
//! highgui's Qt back end ends the process when the display goes away: `exit(1)` when the X
//! server dies mid-run ("The X11 connection broke"), `abort()` when `DISPLAY` names a display
//! nobody serves. Inside the servo process either would cut the robot's command stream on a
//! moving twist. So the window lives in a child (`vs3d live view-window`, hidden): the servo
//! process sends it each overlay and reads back one byte; when the child dies, the servo
//! process notices (a closed pipe, or no answer within [`REPLY_TIMEOUT`]), stops the robot with
//! a zero twist and ends the run as an error, with the child's last words in the message.
//!
//! The protocol, on the child's standard input and output: the child writes `R` once its window
//! is open; then, per frame, the parent writes `F`, width and height (u32, little endian) and
//! `width · height · 3` bytes of packed BGR, and the child answers `.` (nothing) or `q` (the
//! user asked to quit: `q`, Esc or the window closed). End of input ends the child (exit 0).

use anyhow::{anyhow, bail, Context};
use std::io::{Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use vs3d::vision::view::ViewEvent;

/// How long the child may take to open its window.
const READY_TIMEOUT: Duration = Duration::from_secs(20);
/// How long the child may take to show one frame before it counts as gone (a frozen display
/// must not freeze the control loop for longer).
const REPLY_TIMEOUT: Duration = Duration::from_secs(3);
/// The largest frame the child accepts (a 4K BGR frame is 25 MB).
const MAX_FRAME_BYTES: usize = 64 << 20;

/// The parent's side: a window in a child process.
pub struct ViewProcess {
    child: Child,
    stdin: Option<ChildStdin>,
    replies: Receiver<u8>,
    stderr: Arc<Mutex<String>>,
    display: String,
}

fn display_name() -> String {
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .find_map(|v| {
            std::env::var(v)
                .ok()
                .filter(|s| !s.is_empty())
                .map(|s| format!("{v}={s}"))
        })
        .unwrap_or_else(|| "no display".into())
}

impl ViewProcess {
    /// Start the child and wait until its window is open. Errors say why (no display named, a
    /// display that cannot be reached, a viewer that crashed).
    pub fn open(title: &str) -> anyhow::Result<Self> {
        if !vs3d::vision::view::display_available() {
            bail!(
                "--view needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is set: run \
                 without --view (the status line goes to standard error), or under xvfb-run"
            );
        }
        let exe = std::env::current_exe().context("--view: cannot find the vs3d executable")?;
        let mut child = Command::new(exe)
            .args(["live", "view-window", "--title", title])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("--view: cannot start the viewer process")?;
        let (stdout, stderr) = match (child.stdout.take(), child.stderr.take()) {
            (Some(o), Some(e)) => (o, e),
            _ => bail!("--view: the viewer process has no pipes"),
        };
        let (tx, replies) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            // Unbuffered on purpose: each answer is one byte, wanted as soon as it is written.
            let mut stdout = stdout;
            let mut buf = [0u8; 64];
            while let Ok(n) = stdout.read(&mut buf) {
                if n == 0 || buf[..n].iter().any(|b| tx.send(*b).is_err()) {
                    return;
                }
            }
        });
        let said = Arc::new(Mutex::new(String::new()));
        let s = said.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            let mut stderr = stderr;
            while let Ok(n) = stderr.read(&mut buf) {
                if n == 0 {
                    return;
                }
                if let Ok(mut t) = s.lock() {
                    t.push_str(&String::from_utf8_lossy(&buf[..n]));
                    // Keep the end: the last words are the ones that explain.
                    if t.len() > 8192 {
                        let cut = t.len() - 4096;
                        let cut = (cut..t.len()).find(|i| t.is_char_boundary(*i)).unwrap_or(0);
                        t.drain(..cut);
                    }
                }
            }
        });
        let mut v = ViewProcess {
            stdin: child.stdin.take(),
            child,
            replies,
            stderr: said,
            display: display_name(),
        };
        match v.replies.recv_timeout(READY_TIMEOUT) {
            Ok(b'R') => Ok(v),
            Ok(b) => Err(v.gone(&format!(
                "it answered {b:#04x} instead of opening its window"
            ))),
            Err(RecvTimeoutError::Timeout) => {
                Err(v.gone(&format!("no window within {} s", READY_TIMEOUT.as_secs())))
            }
            Err(RecvTimeoutError::Disconnected) => Err(v.gone("it ended before opening a window")),
        }
        .map_err(|e| {
            e.context(format!(
                "--view: cannot open a window on {}: is a display server running there? Run \
                 without --view, or under xvfb-run",
                display_name()
            ))
        })
    }

    /// End the child and say what happened to it.
    fn gone(&mut self, what: &str) -> anyhow::Error {
        self.stdin = None;
        let _ = self.child.kill();
        let status = self
            .child
            .wait()
            .map(
                |s| match (s.code(), std::os::unix::process::ExitStatusExt::signal(&s)) {
                    (Some(c), _) => format!("exit code {c}"),
                    (None, Some(sig)) => format!("killed by signal {sig}"),
                    _ => s.to_string(),
                },
            )
            .unwrap_or_else(|e| format!("unknown status: {e}"));
        // The reader thread may still be copying the last words.
        std::thread::sleep(Duration::from_millis(50));
        let said = self
            .stderr
            .lock()
            .map(|t| {
                t.lines()
                    .rev()
                    .map(str::trim)
                    .find(|l| !l.is_empty())
                    .unwrap_or("")
                    .to_string()
            })
            .unwrap_or_default();
        let said = if said.is_empty() {
            String::new()
        } else {
            format!("; it said: {said}")
        };
        anyhow!(
            "the viewer process on {}: {what} ({status}{said})",
            self.display
        )
    }

    /// Show one packed BGR frame; what the user did. An error when the window's process is
    /// gone (its display died) or did not answer within [`REPLY_TIMEOUT`].
    pub fn show(&mut self, bgr: &[u8], width: u32, height: u32) -> anyhow::Result<ViewEvent> {
        let need = width as usize * height as usize * 3;
        if bgr.len() != need || need == 0 || need > MAX_FRAME_BYTES {
            bail!(
                "--view: a {width}×{height} frame needs {need} bytes of BGR, got {}",
                bgr.len()
            );
        }
        let mut head = [0u8; 9];
        head[0] = b'F';
        head[1..5].copy_from_slice(&width.to_le_bytes());
        head[5..9].copy_from_slice(&height.to_le_bytes());
        let sent = match self.stdin.as_mut() {
            Some(w) => w
                .write_all(&head)
                .and_then(|_| w.write_all(bgr))
                .and_then(|_| w.flush()),
            None => Err(std::io::Error::other("closed")),
        };
        if let Err(e) = sent {
            return Err(self.gone(&format!("the window went away ({e})")));
        }
        match self.replies.recv_timeout(REPLY_TIMEOUT) {
            Ok(b'q') => Ok(ViewEvent::Quit),
            Ok(_) => Ok(ViewEvent::None),
            Err(RecvTimeoutError::Timeout) => Err(self.gone(&format!(
                "the window did not answer within {} s",
                REPLY_TIMEOUT.as_secs()
            ))),
            Err(RecvTimeoutError::Disconnected) => Err(self.gone("the window went away")),
        }
    }
}

impl Drop for ViewProcess {
    /// Close the child's input (it ends by itself), then make sure it is gone.
    fn drop(&mut self) {
        self.stdin = None;
        for _ in 0..50 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The child's side (`vs3d live view-window`): open the window, then show frames until the
/// input ends. The terminal's signals (INT, QUIT, HUP) are the servo process's to handle:
/// here they are ignored, and the child ends when the servo process closes its input.
pub fn serve(title: &str) -> anyhow::Result<i32> {
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGQUIT,
        signal_hook::consts::SIGHUP,
    ] {
        // SAFETY: the handler does nothing, which is async-signal-safe.
        unsafe { signal_hook::low_level::register(sig, || {}) }
            .context("cannot ignore the terminal's signals")?;
    }
    let mut window = vs3d::vision::view::Viewer::open(title)?;
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let stdout = std::io::stdout();
    let mut output = stdout.lock();
    if output.write_all(b"R").and_then(|_| output.flush()).is_err() {
        return Ok(0);
    }
    let mut buf = Vec::new();
    loop {
        let mut head = [0u8; 9];
        match input.read_exact(&mut head) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(0),
            Err(e) => bail!("view-window: reading a frame: {e}"),
        }
        if head[0] != b'F' {
            bail!("view-window: not a frame (a {:#04x} byte)", head[0]);
        }
        let w = u32::from_le_bytes([head[1], head[2], head[3], head[4]]);
        let h = u32::from_le_bytes([head[5], head[6], head[7], head[8]]);
        let need = (w as usize)
            .checked_mul(h as usize)
            .and_then(|n| n.checked_mul(3))
            .filter(|n| *n > 0 && *n <= MAX_FRAME_BYTES)
            .ok_or_else(|| anyhow!("view-window: a {w}×{h} frame is too large"))?;
        buf.resize(need, 0);
        if let Err(e) = input.read_exact(&mut buf) {
            if e.kind() == std::io::ErrorKind::UnexpectedEof {
                return Ok(0);
            }
            bail!("view-window: reading a frame: {e}");
        }
        let reply: &[u8] = match window.show(&buf, w, h)? {
            ViewEvent::Quit => b"q",
            ViewEvent::None => b".",
        };
        if output
            .write_all(reply)
            .and_then(|_| output.flush())
            .is_err()
        {
            return Ok(0);
        }
    }
}

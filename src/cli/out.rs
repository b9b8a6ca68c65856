//! Standard output and standard error without panics.
//!
//! `println!`/`eprintln!` panic (exit 101, with a backtrace hint) when the stream cannot be
//! written: a closed pipe (`vs3d replay … --json | true`), a full disk (`> /dev/full`). Every
//! line vs3d prints goes through [`outln!`]/[`out!`] (standard output) and [`errln!`]/[`err!`]
//! (standard error) instead: a failed write is remembered (the first failure of each stream),
//! the following writes to that stream are skipped, and the command goes on (a servo loop must
//! still finish with a zero twist, the files in `--out` are still written). At the end,
//! [`exit_code`] turns the failure into one message and a non-zero exit code: a closed
//! standard output (broken pipe) exits quietly with 141 (128 + SIGPIPE, what a shell reports for
//! a program killed by a closed pipe); any other write error prints
//! `error: cannot write to standard output: …` once and exits 1 (or the command's own non-zero
//! code).

use std::fmt;
use std::io::{self, Write};
use std::sync::Mutex;

/// The first write error of standard output (its kind and text).
static STDOUT_FAILED: Mutex<Option<(io::ErrorKind, String)>> = Mutex::new(None);
/// Whether a write to standard error failed.
static STDERR_FAILED: Mutex<bool> = Mutex::new(false);

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

thread_local! {
    /// While [`capture`] runs on this thread: what its command printed (stdout, stderr).
    static CAPTURED: std::cell::RefCell<Option<(String, String)>> =
        const { std::cell::RefCell::new(None) };
}

/// What a command run by [`capture`] printed.
#[derive(Debug, Default, Clone)]
pub struct Captured {
    pub stdout: String,
    pub stderr: String,
}

/// Run `f` with this thread's [`outln!`]/[`errln!`] output kept in memory instead of written
/// to the process's streams (the Python package runs commands in-process this way, one per
/// thread). Nested calls keep the outer capture.
pub fn capture<T>(f: impl FnOnce() -> T) -> (T, Captured) {
    let outer = CAPTURED.with(|c| c.borrow_mut().replace(Default::default()));
    let r = f();
    let got = CAPTURED.with(|c| {
        let mut c = c.borrow_mut();
        let got = c.take().unwrap_or_default();
        *c = outer;
        got
    });
    (
        r,
        Captured {
            stdout: got.0,
            stderr: got.1,
        },
    )
}

/// Whether this thread's output is being captured (progress bars stay hidden then).
pub fn capturing() -> bool {
    CAPTURED.with(|c| c.borrow().is_some())
}

/// Append to this thread's capture; false when nothing captures.
fn captured(args: fmt::Arguments, stderr: bool) -> bool {
    CAPTURED.with(|c| match c.borrow_mut().as_mut() {
        Some((o, e)) => {
            let buf = if stderr { e } else { o };
            let _ = fmt::Write::write_fmt(buf, args);
            true
        }
        None => false,
    })
}

/// Write to standard output (flushed); on failure remember the error and skip later writes.
pub fn stdout(args: fmt::Arguments) {
    if captured(args, false) {
        return;
    }
    if lock(&STDOUT_FAILED).is_some() {
        return;
    }
    let mut o = io::stdout().lock();
    if let Err(e) = o.write_fmt(args).and_then(|()| o.flush()) {
        *lock(&STDOUT_FAILED) = Some((e.kind(), e.to_string()));
    }
}

/// Write to standard error; a failure is remembered (nothing else can report it).
pub fn stderr(args: fmt::Arguments) {
    if captured(args, true) {
        return;
    }
    if *lock(&STDERR_FAILED) {
        return;
    }
    let mut e = io::stderr().lock();
    if e.write_fmt(args).and_then(|()| e.flush()).is_err() {
        *lock(&STDERR_FAILED) = true;
    }
}

/// The exit code of a command that returned `code`, given what happened to its output: see
/// the module doc. Prints the standard-output error (once) when there is one to print.
pub fn exit_code(code: i32) -> i32 {
    // Anything still buffered (a `print!` without a newline is flushed already; this is cheap).
    if lock(&STDOUT_FAILED).is_none() {
        if let Err(e) = io::stdout().lock().flush() {
            *lock(&STDOUT_FAILED) = Some((e.kind(), e.to_string()));
        }
    }
    let failed = lock(&STDOUT_FAILED).clone();
    let mut code = code;
    match failed {
        None => {}
        Some((io::ErrorKind::BrokenPipe, _)) if code == 0 => code = 141,
        Some((io::ErrorKind::BrokenPipe, _)) => {}
        Some((_, msg)) => {
            stderr(format_args!(
                "error: cannot write to standard output: {msg}\n"
            ));
            if code == 0 {
                code = 1;
            }
        }
    }
    if *lock(&STDERR_FAILED) && code == 0 {
        code = 1;
    }
    code
}

/// `println!` to standard output, without the panic (see the module doc).
macro_rules! outln {
    () => { $crate::cli::out::stdout(format_args!("\n")) };
    ($($t:tt)*) => { $crate::cli::out::stdout(format_args!("{}\n", format_args!($($t)*))) };
}

/// `print!` to standard output, without the panic.
#[allow(unused_macros)]
macro_rules! out {
    ($($t:tt)*) => { $crate::cli::out::stdout(format_args!($($t)*)) };
}

/// `eprintln!` to standard error, without the panic.
macro_rules! errln {
    () => { $crate::cli::out::stderr(format_args!("\n")) };
    ($($t:tt)*) => { $crate::cli::out::stderr(format_args!("{}\n", format_args!($($t)*))) };
}

/// `eprint!` to standard error, without the panic.
#[allow(unused_macros)]
macro_rules! err {
    ($($t:tt)*) => { $crate::cli::out::stderr(format_args!($($t)*)) };
}

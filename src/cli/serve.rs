//! `lcv serve`: one MPC controller held by a long-running process, driven by JSON Lines
//! (the protocol of [`crate::control::protocol`]): on stdin/stdout, or over TCP with
//! `--listen ADDR`.
//!
//! Over TCP: the address must be a loopback one unless `--allow-remote` is given, which
//! also needs `--token-file`; with a token every connection must first send
//! `{"type":"auth","token":"..."}` (reply `ok`, or `error` and the connection closes).
//! One client controls at a time: another connection meanwhile gets an `error` (`busy`)
//! and is closed. A client silent for `--idle-timeout-s` (or stalled mid-message) is
//! disconnected; one that disconnects mid-message loses only that message. The
//! controller outlives its connections; `shutdown` ends the server.

use std::io::{self, BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::control::protocol::{read_message, Read, Reply, Session, MAX_MESSAGE_BYTES};
use crate::error::{Error, Result};

/// Arguments of `lcv serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Longest message read (bytes); a longer line gets an error reply and is skipped.
    #[arg(long, default_value_t = MAX_MESSAGE_BYTES)]
    pub max_message_bytes: usize,
    /// Serve TCP on this address (`127.0.0.1:PORT`; port 0 picks a free one) instead of
    /// stdin/stdout; the address bound is printed on stdout.
    #[arg(long)]
    pub listen: Option<String>,
    /// Allow a `--listen` address that is not a loopback one (needs `--token-file`).
    #[arg(long)]
    pub allow_remote: bool,
    /// File holding the shared token every TCP connection must present first.
    #[arg(long)]
    pub token_file: Option<String>,
    /// Seconds a TCP client may stay silent, or stall mid-message, before it is disconnected.
    #[arg(long, default_value_t = 30.0)]
    pub idle_timeout_s: f64,
}

/// Serves stdin to stdout, or TCP with `--listen`, until `shutdown` (or the input's end).
pub fn run(a: Args) -> Result<()> {
    if a.max_message_bytes == 0 || a.max_message_bytes > 64 * MAX_MESSAGE_BYTES {
        return Err(Error::invalid("--max-message-bytes", format!("{}: expected 1..={}", a.max_message_bytes, 64 * MAX_MESSAGE_BYTES)));
    }
    match &a.listen {
        None => serve(&mut io::stdin().lock(), &mut io::stdout().lock(), a.max_message_bytes, &mut Session::new()),
        Some(addr) => serve_tcp(addr, &a),
    }
}

fn io_err(e: io::Error) -> Error {
    Error::Failed(format!("lcv serve: {e}"))
}

/// Writes one reply line in a single write (no small trailing segment for Nagle's
/// algorithm to hold back).
fn write_reply(output: &mut impl Write, reply: &Reply) -> io::Result<()> {
    let mut line = serde_json::to_string(reply).map_err(io::Error::other)?;
    line.push('\n');
    output.write_all(line.as_bytes())?;
    output.flush()
}

/// Serves `input` to `output` with `session`: one reply line per message, flushed at once,
/// until `shutdown` or the input's end.
pub fn serve(input: &mut impl BufRead, output: &mut impl Write, limit: usize, session: &mut Session) -> Result<()> {
    let mut buf = Vec::with_capacity(4096);
    while !session.is_done() {
        let reply = match read_message(input, &mut buf, limit).map_err(io_err)? {
            Read::End => break,
            Read::TooLong => Reply::Error { error: format!("message: longer than {limit} bytes") },
            Read::Line(_) => match std::str::from_utf8(&buf) {
                Ok(text) if text.trim().is_empty() => continue,
                Ok(text) => session.handle(text),
                Err(e) => Reply::Error { error: format!("message: not UTF-8 ({e})") },
            },
        };
        write_reply(output, &reply).map_err(io_err)?;
    }
    Ok(())
}

/// The `auth` message a TCP connection opens with when the server has a token.
#[derive(serde::Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
enum Auth {
    Auth { token: String },
}

/// Whether `a` and `b` are equal, in a time that does not depend on where they differ.
fn same_token(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Largest `--token-file` read (bytes): a token is one line.
pub const TOKEN_FILE_BYTES: u64 = 64 << 10;

fn serve_tcp(addr: &str, a: &Args) -> Result<()> {
    let sock: SocketAddr = addr.parse().map_err(|e| Error::invalid("--listen", format!("`{addr}`: {e}")))?;
    if !sock.ip().is_loopback() && !a.allow_remote {
        return Err(Error::invalid("--listen", format!("`{addr}` is not a loopback address: add --allow-remote and --token-file")));
    }
    let token = match &a.token_file {
        Some(p) => {
            let t = crate::io::read_text_limited(p, TOKEN_FILE_BYTES)
                .map_err(|e| Error::invalid("--token-file", e.to_string()))?
                .trim()
                .to_string();
            if t.len() < 16 {
                return Err(Error::invalid("--token-file", "the token must have at least 16 characters"));
            }
            Some(t)
        }
        None if a.allow_remote => return Err(Error::invalid("--token-file", "required with --allow-remote")),
        None => None,
    };
    if !(a.idle_timeout_s.is_finite() && a.idle_timeout_s > 0.0 && a.idle_timeout_s <= 86_400.0) {
        return Err(Error::invalid("--idle-timeout-s", format!("{}: expected (0, 86400] s", a.idle_timeout_s)));
    }
    let idle = Duration::from_secs_f64(a.idle_timeout_s);
    let listener = TcpListener::bind(sock).map_err(|e| Error::invalid("--listen", format!("`{addr}`: {e}")))?;
    let local = listener.local_addr().map_err(io_err)?;
    println!("listening on {local}");
    io::stdout().flush().map_err(io_err)?;
    let wake = if local.ip().is_unspecified() { SocketAddr::new(std::net::Ipv4Addr::LOCALHOST.into(), local.port()) } else { local };
    let session = Arc::new(Mutex::new(Session::new()));
    let busy = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let limit = a.max_message_bytes;
    for stream in listener.incoming() {
        if done.load(Ordering::SeqCst) {
            break;
        }
        let Ok(mut stream) = stream else { continue };
        if busy.swap(true, Ordering::SeqCst) {
            std::thread::spawn(move || refuse(&mut stream));
            continue;
        }
        let (session, busy, done, token) = (session.clone(), busy.clone(), done.clone(), token.clone());
        std::thread::spawn(move || {
            let mut s = session.lock().unwrap_or_else(|e| e.into_inner());
            let _ = client(stream, &mut s, token.as_deref(), limit, idle);
            if s.is_done() {
                done.store(true, Ordering::SeqCst);
                drop(s);
                // Wakes the accept loop so that it sees `done`.
                let _ = TcpStream::connect(wake);
            }
            busy.store(false, Ordering::SeqCst);
        });
    }
    Ok(())
}

/// Tells a client the server is busy and closes: the write side first, then what the
/// client sent meanwhile is read (briefly) so that the close does not reset the reply.
fn refuse(stream: &mut TcpStream) {
    let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
    let _ = stream.set_read_timeout(Some(Duration::from_millis(200)));
    let _ = write_reply(stream, &Reply::Error { error: "busy: another client is connected".into() });
    let _ = stream.shutdown(std::net::Shutdown::Write);
    let mut sink = [0u8; 4096];
    let mut total = 0;
    while let Ok(n) = io::Read::read(stream, &mut sink) {
        total += n;
        if n == 0 || total > 1 << 16 {
            break;
        }
    }
}

/// Serves one TCP client until it disconnects, stalls, fails to authenticate or shuts the
/// server down.
fn client(stream: TcpStream, session: &mut Session, token: Option<&str>, limit: usize, idle: Duration) -> io::Result<()> {
    stream.set_read_timeout(Some(idle))?;
    stream.set_write_timeout(Some(idle))?;
    stream.set_nodelay(true)?;
    let mut writer = stream.try_clone()?;
    let mut reader = BufReader::new(stream);
    if let Some(t) = token {
        let mut buf = Vec::new();
        let ok = matches!(read_message(&mut reader, &mut buf, limit.min(4096))?, Read::Line(_))
            && matches!(serde_json::from_slice::<Auth>(&buf), Ok(Auth::Auth { token }) if same_token(token.as_bytes(), t.as_bytes()));
        if !ok {
            return write_reply(
                &mut writer,
                &Reply::Error { error: "auth: the first message must be {\"type\":\"auth\",\"token\":...} with the server's token".into() },
            );
        }
        write_reply(&mut writer, &Reply::Ok)?;
    }
    match serve(&mut reader, &mut writer, limit, session) {
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = write_reply(&mut writer, &Reply::Error { error: format!("connection: {e}; disconnected") });
            Err(io::Error::other(e.to_string()))
        }
    }
}

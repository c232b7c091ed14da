//! `lcv serve`: one MPC controller held by a long-running process, driven by JSON Lines
//! on stdin, one reply line per message on stdout (the protocol of
//! [`crate::control::protocol`]).

use std::io::{self, BufRead, Write};

use crate::control::protocol::{read_message, Read, Reply, Session, MAX_MESSAGE_BYTES};
use crate::error::{Error, Result};

/// Arguments of `lcv serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Longest message read (bytes); a longer line gets an error reply and is skipped.
    #[arg(long, default_value_t = MAX_MESSAGE_BYTES)]
    pub max_message_bytes: usize,
}

/// Serves stdin to stdout until `shutdown` or the end of the input.
pub fn run(a: Args) -> Result<()> {
    if a.max_message_bytes == 0 || a.max_message_bytes > 64 * MAX_MESSAGE_BYTES {
        return Err(Error::invalid("--max-message-bytes", format!("{}: expected 1..={}", a.max_message_bytes, 64 * MAX_MESSAGE_BYTES)));
    }
    serve(&mut io::stdin().lock(), &mut io::stdout().lock(), a.max_message_bytes)
}

/// Serves `input` to `output`: one reply line per message, flushed at once.
pub fn serve(input: &mut impl BufRead, output: &mut impl Write, limit: usize) -> Result<()> {
    let mut session = Session::new();
    let mut buf = Vec::with_capacity(4096);
    let io_err = |e: io::Error| Error::Failed(format!("lcv serve: {e}"));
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
        let line = serde_json::to_string(&reply).map_err(|e| Error::Failed(format!("lcv serve: {e}")))?;
        writeln!(output, "{line}").and_then(|_| output.flush()).map_err(io_err)?;
    }
    Ok(())
}

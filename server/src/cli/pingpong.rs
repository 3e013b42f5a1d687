//! A raw ping-pong over TCP or a Unix socket: the floor under any round trip of `bench`.
//!
//! An echo peer on its own thread returns each 32-byte message; the caller's thread times
//! write-then-read-back with blocking sockets (TCP_NODELAY on both ends for TCP), so the
//! figure is the kernel's and the scheduler's share of a round trip, with no protocol.

use anyhow::{Context, Result};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Bytes in each message, both ways.
pub const MESSAGE_BYTES: usize = 32;

/// Which socket the ping-pong runs over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// TCP on loopback.
    Tcp,
    /// A Unix stream socket in a fresh temporary directory.
    Unix,
}

impl Transport {
    /// Its name in the bench's output.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Tcp => "tcp",
            Transport::Unix => "unix",
        }
    }
}

/// Round-trip times, us, of at most `max_round_trips` messages for at most `duration`.
pub fn round_trips_us(
    transport: Transport,
    duration: Duration,
    max_round_trips: usize,
) -> Result<Vec<u32>> {
    match transport {
        Transport::Tcp => {
            let listener = TcpListener::bind("127.0.0.1:0").context("raw ping-pong: bind")?;
            let addr = listener.local_addr()?;
            let peer = std::thread::spawn(move || -> std::io::Result<()> {
                let (s, _) = listener.accept()?;
                s.set_nodelay(true)?;
                echo(s)
            });
            let s = TcpStream::connect(addr).context("raw ping-pong: connect")?;
            s.set_nodelay(true)?;
            finish(time(s, duration, max_round_trips), peer)
        }
        Transport::Unix => {
            let dir = TempDir::new()?;
            let path = dir.0.join("raw.sock");
            let listener = UnixListener::bind(&path)
                .with_context(|| format!("raw ping-pong: bind {}", path.display()))?;
            let peer = std::thread::spawn(move || -> std::io::Result<()> {
                let (s, _) = listener.accept()?;
                echo(s)
            });
            let s = UnixStream::connect(&path).context("raw ping-pong: connect")?;
            finish(time(s, duration, max_round_trips), peer)
        }
    }
}

fn echo(mut s: impl Read + Write) -> std::io::Result<()> {
    let mut buf = [0u8; MESSAGE_BYTES];
    loop {
        match s.read_exact(&mut buf) {
            Ok(()) => s.write_all(&buf)?,
            // The timing side closed: done.
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e),
        }
    }
}

fn time(
    mut s: impl Read + Write,
    duration: Duration,
    max_round_trips: usize,
) -> std::io::Result<Vec<u32>> {
    let message = [0x5au8; MESSAGE_BYTES];
    let mut back = [0u8; MESSAGE_BYTES];
    let mut latencies_us = Vec::with_capacity(max_round_trips.min(1 << 20));
    let start = Instant::now();
    while latencies_us.len() < max_round_trips && start.elapsed() < duration {
        let t0 = Instant::now();
        s.write_all(&message)?;
        s.read_exact(&mut back)?;
        latencies_us.push(t0.elapsed().as_micros().min(u32::MAX as u128) as u32);
    }
    Ok(latencies_us)
}

/// Joins the echo peer (the timing side's socket is closed by now) and merges errors.
fn finish(
    timed: std::io::Result<Vec<u32>>,
    peer: std::thread::JoinHandle<std::io::Result<()>>,
) -> Result<Vec<u32>> {
    let latencies_us = timed.context("raw ping-pong")?;
    peer.join()
        .map_err(|_| anyhow::anyhow!("raw ping-pong: the echo thread panicked"))?
        .context("raw ping-pong: echo peer")?;
    Ok(latencies_us)
}

/// A fresh directory under the system's temporary directory, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Result<Self> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let dir =
            std::env::temp_dir().join(format!("battery-sim-bench-{}-{nanos}", std::process::id()));
        std::fs::create_dir(&dir)
            .with_context(|| format!("raw ping-pong: cannot create {}", dir.display()))?;
        Ok(Self(dir))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

//! A raw ping-pong over TCP or a Unix socket: the floor under any round trip of `bench`.
//!
//! An echo peer returns each 32-byte message; the caller's thread times write-then-read-back
//! with blocking sockets (TCP_NODELAY on both ends for TCP), so the figure is the kernel's
//! and the scheduler's share of a round trip, with no protocol. The peer is either a second
//! `battery-sim` process (`battery-sim raw-echo`, what a client and a server pay: each side
//! may sleep on its own core) or a thread of the caller (no cross-process wake-up).

use anyhow::{Context, Result};
use clap::Args;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Bytes in each message, both ways.
pub const MESSAGE_BYTES: usize = 32;

/// Longest a peer process may take to connect, s.
const PEER_CONNECT_S: f64 = 10.0;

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

/// Where the echo peer runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// A child process (`battery-sim raw-echo`), as a server is to its client.
    Process,
    /// A thread of this process.
    Thread,
}

/// Flags of the hidden `battery-sim raw-echo`: the peer process of the ping-pong.
#[derive(Debug, Args)]
pub struct RawEchoArgs {
    /// Where the timing side listens: HOST:PORT or unix:PATH.
    #[arg(long)]
    pub connect: String,
}

/// Connects to the timing side and echoes every message until it closes.
pub fn raw_echo(a: RawEchoArgs) -> Result<()> {
    let echoed = match a.connect.strip_prefix("unix:") {
        Some(path) => echo(UnixStream::connect(path).context("raw-echo: connect")?),
        None => {
            let s = TcpStream::connect(&a.connect).context("raw-echo: connect")?;
            s.set_nodelay(true)?;
            echo(s)
        }
    };
    echoed.context("raw-echo")
}

/// Round-trip times, us, of at most `max_round_trips` messages for at most `duration`.
pub fn round_trips_us(
    transport: Transport,
    peer: Peer,
    duration: Duration,
    max_round_trips: usize,
) -> Result<Vec<u32>> {
    match transport {
        Transport::Tcp => {
            let listener = TcpListener::bind("127.0.0.1:0").context("raw ping-pong: bind")?;
            let addr = listener.local_addr()?.to_string();
            match peer {
                Peer::Thread => {
                    let echoer = std::thread::spawn(move || {
                        let (s, _) = listener.accept()?;
                        s.set_nodelay(true)?;
                        echo(s)
                    });
                    let s = TcpStream::connect(&addr).context("raw ping-pong: connect")?;
                    s.set_nodelay(true)?;
                    join_thread(time(s, duration, max_round_trips), echoer)
                }
                Peer::Process => {
                    let child = spawn_peer(&addr)?;
                    listener.set_nonblocking(true)?;
                    let accept = || match listener.accept() {
                        Ok((s, _)) => {
                            s.set_nonblocking(false)?;
                            s.set_nodelay(true)?;
                            Ok(Some(s))
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
                        Err(e) => Err(e),
                    };
                    with_child(child, accept, |s| time(s, duration, max_round_trips))
                }
            }
        }
        Transport::Unix => {
            let dir = TempDir::new()?;
            let path = dir.0.join("raw.sock");
            let listener = UnixListener::bind(&path)
                .with_context(|| format!("raw ping-pong: bind {}", path.display()))?;
            match peer {
                Peer::Thread => {
                    let echoer = std::thread::spawn(move || echo(listener.accept()?.0));
                    let s = UnixStream::connect(&path).context("raw ping-pong: connect")?;
                    join_thread(time(s, duration, max_round_trips), echoer)
                }
                Peer::Process => {
                    let child = spawn_peer(&format!("unix:{}", path.display()))?;
                    listener.set_nonblocking(true)?;
                    let accept = || match listener.accept() {
                        Ok((s, _)) => s.set_nonblocking(false).map(|()| Some(s)),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
                        Err(e) => Err(e),
                    };
                    with_child(child, accept, |s| time(s, duration, max_round_trips))
                }
            }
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

/// Joins the echo thread (the timing side's socket is closed by now) and merges errors.
fn join_thread(
    timed: std::io::Result<Vec<u32>>,
    echoer: std::thread::JoinHandle<std::io::Result<()>>,
) -> Result<Vec<u32>> {
    let latencies_us = timed.context("raw ping-pong")?;
    echoer
        .join()
        .map_err(|_| anyhow::anyhow!("raw ping-pong: the echo thread panicked"))?
        .context("raw ping-pong: echo peer")?;
    Ok(latencies_us)
}

/// Starts `battery-sim raw-echo --connect ADDR` (this very binary).
fn spawn_peer(addr: &str) -> Result<Child> {
    let exe = std::env::current_exe().context("raw ping-pong: cannot find this binary")?;
    Command::new(exe)
        .args(["raw-echo", "--connect", addr])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .context("raw ping-pong: cannot start the echo process")
}

/// Waits for the peer process to connect (`accept` polls a non-blocking listener, so that a
/// peer that dies first is noticed), times the round trips, then waits for the peer to see
/// the socket close and exit. The child is killed on every early return.
fn with_child<S>(
    mut child: Child,
    mut accept: impl FnMut() -> std::io::Result<Option<S>>,
    timed: impl FnOnce(S) -> std::io::Result<Vec<u32>>,
) -> Result<Vec<u32>> {
    let start = Instant::now();
    let socket = loop {
        match accept() {
            Ok(Some(s)) => break Ok(s),
            Ok(None) => {}
            Err(e) => break Err(anyhow::Error::new(e).context("raw ping-pong: accept")),
        }
        let exited = match child.try_wait() {
            Ok(exited) => exited,
            Err(e) => break Err(anyhow::Error::new(e).context("raw ping-pong: echo process")),
        };
        if exited.is_some() || start.elapsed().as_secs_f64() > PEER_CONNECT_S {
            break Err(anyhow::anyhow!(
                "raw ping-pong: the echo process did not connect ({exited:?})"
            ));
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let latencies_us = socket.and_then(|s| timed(s).context("raw ping-pong"));
    if latencies_us.is_err() {
        let _ = child.kill();
    }
    let status = child.wait().context("raw ping-pong: echo process")?;
    let latencies_us = latencies_us?;
    anyhow::ensure!(
        status.success(),
        "raw ping-pong: the echo process failed ({status})"
    );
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

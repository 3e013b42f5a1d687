//! Harness for end-to-end tests: starts the workspace's real binaries on loopback.
//!
//! The binaries are looked up beside the test executable (`target/<profile>/`); build them
//! first with `cargo build --workspace --bins` (same profile), as `scripts/test.sh` does.

use battery_proto::v1::plant_service_client::PlantServiceClient;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use tonic::transport::Channel;

/// Path of a workspace binary built with the same profile as the running test.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target/<profile>/deps");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: build it first (cargo build --release --workspace --bins; scripts/test.sh does)",
        path.display()
    );
    path
}

/// A running `battery-sim serve` (an ephemeral loopback port unless started with
/// [`Server::start_at`]); killed when dropped.
pub struct Server {
    child: Child,
    /// `http://127.0.0.1:PORT`, or `unix:PATH`.
    pub endpoint: String,
    /// `127.0.0.1:PORT`, or `unix:PATH`.
    pub addr: String,
}

impl Server {
    /// Starts the server on an ephemeral loopback port with extra flags and waits for its
    /// "listening on" line.
    pub fn start(extra: &[&str]) -> Self {
        Self::start_at("127.0.0.1:0", extra)
    }

    /// Starts the server listening on `addr` (`IP:PORT` or `unix:PATH`) with extra flags
    /// and waits for its "listening on" line.
    pub fn start_at(addr: &str, extra: &[&str]) -> Self {
        let mut child = Command::new(binary("battery-sim"))
            .args(["serve", "--addr", addr])
            .args(extra)
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start battery-sim serve");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("read first line");
        let addr = line
            .trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_string();
        let endpoint = if addr.starts_with("unix:") {
            addr.clone()
        } else {
            format!("http://{addr}")
        };
        Self {
            child,
            endpoint,
            addr,
        }
    }

    /// A new client on its own TCP connection (over a Unix socket, connect with
    /// `battery_sim::transport::connect`).
    pub async fn client(&self) -> PlantServiceClient<Channel> {
        let channel = Channel::from_shared(self.endpoint.clone())
            .expect("endpoint")
            .connect()
            .await
            .expect("connect");
        PlantServiceClient::new(channel).max_decoding_message_size(64 << 20)
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends SIGTERM and waits up to `timeout` for the process to exit.
    pub fn terminate(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

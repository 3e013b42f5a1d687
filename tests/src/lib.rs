//! Harness for end-to-end tests: starts the workspace's real binaries on loopback.
//!
//! The binaries are looked up beside the test executable (`target/<profile>/`); build them
//! first with `cargo build --workspace --bins` (same profile), as `scripts/test.sh` does.

use battery_proto::v1::plant_service_client::PlantServiceClient;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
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
    /// `IP:PORT` of the metrics endpoint, when started with `--metrics-addr`.
    pub metrics_addr: Option<String>,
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
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
        stdout.read_line(&mut line).expect("read first line");
        let metrics_addr = extra.contains(&"--metrics-addr").then(|| {
            let mut second = String::new();
            stdout.read_line(&mut second).expect("read second line");
            second
                .trim()
                .strip_prefix("metrics on ")
                .unwrap_or_else(|| panic!("unexpected second line {second:?}"))
                .to_string()
        });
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
            metrics_addr,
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

    /// The metrics endpoint's text (`GET /metrics` over HTTP/1.0).
    pub fn scrape(&self) -> String {
        use std::io::{Read, Write};
        let addr = self
            .metrics_addr
            .as_ref()
            .expect("started with --metrics-addr");
        let mut conn = std::net::TcpStream::connect(addr).expect("connect to the metrics");
        conn.set_read_timeout(Some(Duration::from_secs(10)))
            .expect("read timeout");
        conn.write_all(b"GET /metrics HTTP/1.0\r\n\r\n")
            .expect("send the scrape");
        let mut answer = String::new();
        conn.read_to_string(&mut answer).expect("read the scrape");
        let (head, body) = answer.split_once("\r\n\r\n").expect("an HTTP answer");
        assert!(head.starts_with("HTTP/1.0 200"), "{head}");
        body.to_string()
    }

    /// The server's CPU time so far, user and system (from /proc/PID/stat, in clock ticks
    /// of 10 ms: Linux's USER_HZ is 100).
    pub fn cpu_time(&self) -> Duration {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid())).expect("stat");
        // Fields after the command name, which is in parentheses and may hold spaces.
        let fields: Vec<&str> = stat[stat.rfind(')').expect("comm") + 2..]
            .split(' ')
            .collect();
        let ticks: u64 =
            fields[11].parse::<u64>().expect("utime") + fields[12].parse::<u64>().expect("stime");
        Duration::from_millis(ticks * 10)
    }

    /// The server's resident memory, bytes (VmRSS of /proc/PID/status).
    pub fn rss_bytes(&self) -> u64 {
        let status =
            std::fs::read_to_string(format!("/proc/{}/status", self.pid())).expect("status");
        let kib: u64 = status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .expect("VmRSS");
        kib * 1024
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

/// A new empty directory under the system's temp directory, named for the test and unique
/// to this process and moment.
pub fn scratch_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    // Short: a Unix socket path inside it has at most 107 bytes.
    let dir = std::env::temp_dir().join(format!("be2e-{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A [`scratch_dir`] removed when dropped.
pub struct Scratch(PathBuf);

impl Scratch {
    /// A new scratch directory named for the test.
    pub fn new(name: &str) -> Self {
        Self(scratch_dir(name))
    }

    /// The path of `file` inside it.
    pub fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }

    /// That path as a string, for command lines.
    pub fn path_str(&self, file: &str) -> String {
        self.path(file).to_str().unwrap().to_string()
    }

    /// Writes `text` to `file` with permissions `mode`; returns its path.
    pub fn file(&self, file: &str, text: &str, mode: u32) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let path = self.path(file);
        std::fs::write(&path, text).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
        path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Creates a pack over the harness's client and returns its id (panics on a refusal).
pub async fn new_pack(
    c: &mut PlantServiceClient<Channel>,
    req: battery_proto::v1::CreatePackRequest,
) -> String {
    created_pack_id(c.create_pack(req).await)
}

/// The id of the pack a CreatePack call made (panics on a refusal: for calls that must pass).
pub fn created_pack_id(
    created: Result<tonic::Response<battery_proto::v1::CreatePackResponse>, tonic::Status>,
) -> String {
    created
        .expect("CreatePack")
        .into_inner()
        .info
        .expect("CreatePack without info")
        .pack_id
}

/// `ddpg-agent train` with `args`, writing into `out`, running in the background (stdout
/// and stderr piped).
pub fn spawn_train(args: &[&str], out: &Path) -> Child {
    Command::new(binary("ddpg-agent"))
        .arg("train")
        .args(args)
        .arg("--out")
        .arg(out)
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start ddpg-agent")
}

/// Waits for `child` up to `timeout` (killing it past that); its output.
pub fn finish(mut child: Child, timeout: Duration) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > timeout {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "ddpg-agent still running after {timeout:?}:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// The stderr of a run that must have succeeded (panics with it otherwise).
pub fn succeeded(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "ddpg-agent failed:\n{stderr}");
    stderr
}

/// Polls every 5 ms, up to `timeout`, until `ready` holds; false on timeout.
pub fn wait_until(timeout: Duration, mut ready: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if ready() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

/// Starts `ddpg-agent train` with `args` into `out`, SIGKILLs it once its checkpoint
/// (`resume.json`) is at `episodes` or more (it may have written rows and checkpoints past
/// that, which resume must neither repeat nor trust), and returns the checkpoint's episode.
/// Panics if no such checkpoint comes within `timeout` or the run ends first.
pub fn kill_after_checkpoint(args: &[&str], out: &Path, episodes: u64, timeout: Duration) -> u64 {
    let mut child = spawn_train(args, out);
    let checkpointed = || {
        std::fs::read_to_string(out.join("resume.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|p| p["episodes"].as_u64())
            .is_some_and(|e| e >= episodes)
    };
    assert!(
        wait_until(timeout, checkpointed),
        "no checkpoint at {episodes} episodes"
    );
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run ended before it could be killed"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    json(&out.join("resume.json"))["episodes"].as_u64().unwrap()
}

/// Episodes of the server-restart runs.
pub const RESTART_EPISODES: usize = 100;

/// Starts a 100-episode, 4-cell `ddpg-agent train` (seed 5, 30 s reconnection budget) over
/// `endpoints` into `out` and returns it once it has written 30 episodes, so that a server
/// can be killed mid-run.
pub fn spawn_restart_run(endpoints: &[&str], out: &Path, timeout: Duration) -> Child {
    let mut args: Vec<&str> = endpoints.iter().flat_map(|e| ["--endpoint", e]).collect();
    args.extend([
        "--episodes",
        "100",
        "--cells",
        "4",
        "--seed",
        "5",
        "--reconnect-budget-s",
        "30",
    ]);
    let child = spawn_train(&args, out);
    let rows = || std::fs::read_to_string(out.join("metrics.csv")).map_or(0, |t| t.lines().count());
    assert!(
        wait_until(timeout, || rows() > 30),
        "30 episodes never written"
    );
    child
}

/// Checks a finished restart run's `metrics.csv`: one row per completed episode, numbered
/// in order (cut episodes are not rows), and 1 to 4 episodes cut (every unit's open episode
/// when its packs were created again; a unit reset on the step before has none open yet).
pub fn assert_restart_run_complete(out: &Path) {
    let (header, rows) = metrics(out);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(rows.len(), RESTART_EPISODES, "cut episodes are not rows");
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row[col("episode")], (k + 1).to_string());
    }
    let cut: u64 = rows[RESTART_EPISODES - 1][col("cut_episodes")]
        .parse()
        .unwrap();
    assert!((1..=4).contains(&cut), "{cut} episodes cut");
}

/// A run directory's metrics.csv as its header and rows of fields.
pub fn metrics(dir: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut reader = csv::Reader::from_path(dir.join("metrics.csv")).unwrap();
    let header = reader.headers().unwrap().iter().map(String::from).collect();
    let rows = reader
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect();
    (header, rows)
}

/// The columns of metrics.csv that the seed does not decide: `wall_s`, the wall-clock time
/// since the run started. Every other column is computed from the plant's answers, the
/// networks and the seeded random streams only.
pub const WALL_TIME_COLUMNS: [&str; 1] = ["wall_s"];

/// Asserts that run directory `got` wrote `expected`'s metrics.csv (the same header, rows
/// and fields, text for text, except the [`WALL_TIME_COLUMNS`]) and the same outcome in
/// `summary.json` (charge time, returns, episodes, updates); `what` names the case.
pub fn assert_same_metrics(expected: &Path, got: &Path, what: &str) {
    let (a, b) = (
        json(&expected.join("summary.json")),
        json(&got.join("summary.json")),
    );
    for key in [
        "charge_time_s",
        "test_return",
        "mean_test_return",
        "episodes",
        "updates",
    ] {
        assert_eq!(a[key], b[key], "{what}: summary {key}");
    }
    let (header, want) = metrics(expected);
    let (got_header, have) = metrics(got);
    assert_eq!(header, got_header, "{what}: header");
    assert_eq!(want.len(), have.len(), "{what}: rows");
    for (k, (e, g)) in want.iter().zip(&have).enumerate() {
        for (c, name) in header.iter().enumerate() {
            if !WALL_TIME_COLUMNS.contains(&name.as_str()) {
                assert_eq!(e[c], g[c], "{what}: row {k} column {name}");
            }
        }
    }
}

/// A JSON file's value.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

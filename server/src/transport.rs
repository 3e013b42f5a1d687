//! Where the plant server listens and how clients reach it: TCP (`HOST:PORT`, the default;
//! TLS for `https://` endpoints) or a Unix socket (`unix:PATH`), for `serve --addr` and
//! every client's `--endpoint`.

use crate::credentials::{Bearer, Credentials};
use anyhow::{bail, Context, Result};
use hyper_util::rt::TokioIo;
use std::fmt;
use std::net::SocketAddr;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use tokio::net::{TcpListener, UnixListener, UnixStream};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

/// HTTP/2 flow-control window, bytes, for streams and connections, on both sides.
///
/// A 1024-cell step response is about 130 KB: with HTTP/2's default 64 KB windows it would
/// wait on window updates every step.
pub const HTTP2_WINDOW_BYTES: u32 = 16 << 20;

/// A transport address: `HOST:PORT` over TCP or `unix:PATH` over a Unix socket.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// A TCP socket address, as `serve --addr` takes it.
    Tcp(SocketAddr),
    /// A TCP server named by URI (`http://host:port`, or `https://host:port` for TLS), as
    /// clients take it.
    TcpUri(String),
    /// The path of a Unix socket.
    Unix(PathBuf),
}

/// Splits `unix:PATH` (also `unix:///abs/path`, as gRPC spells it) into its path.
fn unix_path(s: &str) -> Option<Result<PathBuf>> {
    let rest = s.strip_prefix("unix:")?;
    let rest = if rest.starts_with("///") {
        &rest[2..]
    } else {
        rest
    };
    Some(if rest.is_empty() {
        Err(anyhow::anyhow!(
            "{s:?}: the Unix socket path is empty (unix:PATH)"
        ))
    } else {
        Ok(PathBuf::from(rest))
    })
}

impl Address {
    /// Parses a listening address: `HOST:PORT` with a numeric host (port 0 picks a free
    /// one) or `unix:PATH`.
    pub fn listen(s: &str) -> Result<Self> {
        if let Some(path) = unix_path(s) {
            return path.map(Address::Unix);
        }
        if s.contains("://") {
            bail!("{s:?} is a URL; --addr takes HOST:PORT (e.g. 127.0.0.1:50051) or unix:PATH");
        }
        s.parse::<SocketAddr>().map(Address::Tcp).map_err(|_| {
            anyhow::anyhow!(
                "{s:?} is not an address to listen on: expected IP:PORT (e.g. 127.0.0.1:50051, [::1]:0) or unix:PATH"
            )
        })
    }

    /// Parses a client endpoint: `http://HOST:PORT`, `https://HOST:PORT`, `HOST:PORT`
    /// (taken as http) or `unix:PATH`.
    pub fn endpoint(s: &str) -> Result<Self> {
        if let Some(path) = unix_path(s) {
            return path.map(Address::Unix);
        }
        let uri = match s.split_once("://") {
            Some(("http" | "https", _)) => s.to_string(),
            Some((scheme, _)) => bail!(
                "{s:?}: scheme {scheme:?} is not supported; use http://HOST:PORT, https://HOST:PORT or unix:PATH"
            ),
            None => format!("http://{s}"),
        };
        let parsed: tonic::codegen::http::Uri = uri.parse().map_err(|e| {
            anyhow::anyhow!("{s:?} is not an endpoint ({e}); use http://HOST:PORT, https://HOST:PORT or unix:PATH")
        })?;
        if parsed.port_u16().is_none() || !matches!(parsed.host(), Some(h) if !h.is_empty()) {
            bail!("{s:?} names no host and port; use http://HOST:PORT, https://HOST:PORT or unix:PATH");
        }
        Ok(Address::TcpUri(uri))
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Address::Tcp(a) => write!(f, "{a}"),
            Address::TcpUri(u) => write!(f, "{u}"),
            Address::Unix(p) => write!(f, "unix:{}", p.display()),
        }
    }
}

impl FromStr for Address {
    type Err = anyhow::Error;

    /// Parses a listening address (see [`Address::listen`]), for `serve --addr`.
    fn from_str(s: &str) -> Result<Self> {
        Address::listen(s)
    }
}

/// A bound listener; a Unix one removes its socket file when dropped.
#[derive(Debug)]
pub enum Listener {
    /// Over TCP.
    Tcp(TcpListener),
    /// Over a Unix socket.
    Unix(UnixListener, SocketFile),
}

impl Listener {
    /// Binds `addr`. A Unix socket path that holds a stale socket (nobody accepting) is
    /// replaced; one with a live server, or anything that is not a socket, is refused.
    pub async fn bind(addr: &Address) -> Result<Self> {
        match addr {
            Address::Tcp(a) => TcpListener::bind(a)
                .await
                .map(Listener::Tcp)
                .with_context(|| format!("cannot listen on {a}")),
            Address::TcpUri(u) => bail!("cannot listen on a URL ({u}); use HOST:PORT"),
            Address::Unix(path) => {
                remove_stale_socket(path).await?;
                let listener = UnixListener::bind(path)
                    .with_context(|| format!("cannot listen on unix:{}", path.display()))?;
                let inode = std::fs::symlink_metadata(path)
                    .with_context(|| format!("cannot stat unix:{}", path.display()))?
                    .ino();
                Ok(Listener::Unix(
                    listener,
                    SocketFile {
                        path: path.clone(),
                        inode,
                    },
                ))
            }
        }
    }

    /// The address actually bound (the port chosen when 0 was asked for).
    pub fn local_addr(&self) -> Result<Address> {
        Ok(match self {
            Listener::Tcp(l) => Address::Tcp(l.local_addr()?),
            Listener::Unix(_, file) => Address::Unix(file.path.clone()),
        })
    }

    /// Serves `router` on this listener until `signal` resolves and connections drain.
    ///
    /// Accepted TCP sockets get TCP_NODELAY: without it a 25 KB response waits ~40 ms for
    /// the peer's delayed ACK.
    pub async fn serve(
        self,
        router: tonic::transport::server::Router,
        signal: impl std::future::Future<Output = ()> + Send,
    ) -> Result<()> {
        match self {
            Listener::Tcp(l) => {
                let incoming = tonic::transport::server::TcpIncoming::from_listener(l, true, None)
                    .map_err(|e| anyhow::anyhow!("cannot configure the listener: {e}"))?;
                router
                    .serve_with_incoming_shutdown(incoming, signal)
                    .await?;
            }
            Listener::Unix(l, _file) => {
                let incoming = tokio_stream::wrappers::UnixListenerStream::new(l);
                router
                    .serve_with_incoming_shutdown(incoming, signal)
                    .await?;
            }
        }
        Ok(())
    }
}

/// A Unix socket file this process bound; removed on drop if it is still the same file.
#[derive(Debug)]
pub struct SocketFile {
    path: PathBuf,
    inode: u64,
}

impl Drop for SocketFile {
    fn drop(&mut self) {
        // Another server may have replaced a socket we no longer listen on: leave theirs.
        if std::fs::symlink_metadata(&self.path).is_ok_and(|m| m.ino() == self.inode) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

async fn remove_stale_socket(path: &Path) -> Result<()> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => bail!("cannot check unix:{}: {e}", path.display()),
    };
    if !meta.file_type().is_socket() {
        bail!(
            "cannot listen on unix:{}: the path exists and is not a socket; refusing to replace it",
            path.display()
        );
    }
    if UnixStream::connect(path).await.is_ok() {
        bail!(
            "cannot listen on unix:{}: another server is accepting on it",
            path.display()
        );
    }
    std::fs::remove_file(path)
        .with_context(|| format!("cannot remove the stale socket unix:{}", path.display()))
}

/// A channel to the plant server that sends the client's bearer token, if any.
pub type PlantChannel = InterceptedService<Channel, Bearer>;

/// Connects a gRPC channel to `endpoint` (`http://HOST:PORT`, `https://HOST:PORT`,
/// `HOST:PORT` or `unix:PATH`), with TCP_NODELAY and [`HTTP2_WINDOW_BYTES`] windows, TLS
/// for https (trusting `credentials`' CA, else the public web roots) and the bearer token.
pub async fn connect(endpoint: &str, credentials: &Credentials) -> Result<PlantChannel> {
    let address = Address::endpoint(endpoint)?;
    let tls = matches!(&address, Address::TcpUri(u) if u.starts_with("https://"));
    if credentials.tls_ca_pem.is_some() && !tls {
        bail!("--tls-ca is given but {endpoint} is not https://HOST:PORT: TLS is only over TCP");
    }
    let configure = |e: Endpoint| {
        e.tcp_nodelay(true)
            .initial_stream_window_size(HTTP2_WINDOW_BYTES)
            .initial_connection_window_size(HTTP2_WINDOW_BYTES)
    };
    let channel = match address {
        Address::Unix(path) => {
            // The URI is only a placeholder: the connector ignores it and dials the path.
            let connector = tower::service_fn(move |_: tonic::codegen::http::Uri| {
                let path = path.clone();
                async move { Ok::<_, std::io::Error>(TokioIo::new(UnixStream::connect(path).await?)) }
            });
            configure(Endpoint::from_static("http://localhost"))
                .connect_with_connector(connector)
                .await
        }
        Address::Tcp(a) => {
            configure(Endpoint::from_shared(format!("http://{a}"))?)
                .connect()
                .await
        }
        Address::TcpUri(uri) => {
            let mut e = configure(Endpoint::from_shared(uri)?);
            if tls {
                let config = match &credentials.tls_ca_pem {
                    Some(pem) => ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem)),
                    None => ClientTlsConfig::new().with_webpki_roots(),
                };
                e = e.tls_config(config)?;
            }
            e.connect().await
        }
    };
    // tonic's transport error repeats its source in its own message: name the cause once.
    let channel = channel.map_err(|e| {
        let cause = std::iter::successors(Some(&e as &dyn std::error::Error), |e| e.source())
            .last()
            .map_or_else(|| e.to_string(), ToString::to_string);
        anyhow::anyhow!("cannot connect to {endpoint}: {cause}")
    })?;
    Ok(InterceptedService::new(channel, credentials.interceptor()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listen_addresses_parse_or_say_what_is_expected() {
        assert_eq!(
            Address::listen("127.0.0.1:0").unwrap(),
            Address::Tcp("127.0.0.1:0".parse().unwrap())
        );
        assert_eq!(
            Address::listen("unix:/tmp/x.sock").unwrap(),
            Address::Unix("/tmp/x.sock".into())
        );
        assert_eq!(
            Address::listen("unix:///tmp/x.sock").unwrap(),
            Address::Unix("/tmp/x.sock".into())
        );
        assert_eq!(
            Address::listen("unix:rel.sock").unwrap(),
            Address::Unix("rel.sock".into())
        );
        for bad in ["unix:", "localhost", "127.0.0.1", "http://127.0.0.1:1", ""] {
            let e = Address::listen(bad).unwrap_err().to_string();
            assert!(
                e.contains("unix:PATH"),
                "{bad:?} gave an unhelpful error: {e}"
            );
        }
    }

    #[test]
    fn endpoints_parse_or_say_what_is_expected() {
        assert_eq!(
            Address::endpoint("http://127.0.0.1:50051").unwrap(),
            Address::TcpUri("http://127.0.0.1:50051".into())
        );
        assert_eq!(
            Address::endpoint("https://h:1").unwrap(),
            Address::TcpUri("https://h:1".into())
        );
        assert_eq!(
            Address::endpoint("localhost:50051").unwrap(),
            Address::TcpUri("http://localhost:50051".into())
        );
        assert_eq!(
            Address::endpoint("unix:/tmp/x.sock").unwrap(),
            Address::Unix("/tmp/x.sock".into())
        );
        for bad in [
            "unix:",
            "ftp://h:1",
            "https://h",
            "http://",
            "h",
            "http://h",
            "a b:1",
            "",
        ] {
            let e = Address::endpoint(bad).unwrap_err().to_string();
            assert!(
                e.contains("unix:PATH"),
                "{bad:?} gave an unhelpful error: {e}"
            );
        }
    }
}

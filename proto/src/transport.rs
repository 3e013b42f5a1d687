//! Transport addresses (TCP `HOST:PORT`, TLS for `https://` endpoints, or a Unix socket
//! `unix:PATH`), as `serve --addr` and every client's `--endpoint` take them, and the
//! client's connection to the plant server.

use crate::credentials::{Bearer, Credentials};
use anyhow::{bail, Result};
use hyper_util::rt::TokioIo;
use std::fmt;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::str::FromStr;
use tokio::net::UnixStream;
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

//! Where the plant server listens: a bound TCP or Unix-socket listener that serves the
//! router (the addresses themselves are `battery_proto::transport::Address`).

use anyhow::{bail, Context, Result};
use battery_proto::transport::Address;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use tokio::net::{TcpListener, UnixListener, UnixStream};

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

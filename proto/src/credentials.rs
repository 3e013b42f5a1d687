//! What a client presents to a server run with TLS and tokens: the CA it trusts
//! (`--tls-ca`) and its bearer token (`--token-file` or `BATTERY_SIM_TOKEN`), for
//! `battery-sim bench` and `ddpg-agent` alike.

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::{Request, Status};

/// The environment variable that holds a client's token when no `--token-file` is given.
pub const TOKEN_ENV: &str = "BATTERY_SIM_TOKEN";

/// Client flags for a server with TLS or tokens (command-line flags with the `cli` feature).
#[derive(Debug, Clone, Default)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct CredentialFlags {
    /// CA certificate (PEM) that signed the server's certificate, for an https:// endpoint
    /// (without it, https:// trusts the public web roots).
    #[cfg_attr(feature = "cli", arg(long))]
    pub tls_ca: Option<PathBuf>,
    /// File whose first line is the bearer token [default: the BATTERY_SIM_TOKEN variable].
    #[cfg_attr(feature = "cli", arg(long))]
    pub token_file: Option<PathBuf>,
}

/// A client's CA and token, loaded.
#[derive(Clone, Default)]
pub struct Credentials {
    /// PEM of the CA to trust for TLS.
    pub tls_ca_pem: Option<Vec<u8>>,
    /// The token, as the `authorization` metadata value `Bearer TOKEN`.
    bearer: Option<MetadataValue<Ascii>>,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the token.
        f.debug_struct("Credentials")
            .field("tls_ca", &self.tls_ca_pem.is_some())
            .field("token", &self.bearer.is_some())
            .finish()
    }
}

impl Credentials {
    /// Reads the CA file and the token (file, else `BATTERY_SIM_TOKEN`, else none).
    pub fn load(flags: &CredentialFlags) -> Result<Self> {
        let tls_ca_pem = flags
            .tls_ca
            .as_ref()
            .map(|p| {
                std::fs::read(p).with_context(|| format!("cannot read --tls-ca {}", p.display()))
            })
            .transpose()?;
        let token = match &flags.token_file {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read --token-file {}", path.display()))?;
                let token = text.lines().next().unwrap_or("").trim();
                if token.is_empty() {
                    bail!("--token-file {} holds no token", path.display());
                }
                Some(token.to_string())
            }
            None => std::env::var(TOKEN_ENV).ok().filter(|t| !t.is_empty()),
        };
        Ok(Self {
            tls_ca_pem,
            bearer: token.map(|t| bearer(&t)).transpose()?,
        })
    }

    /// The interceptor that adds `authorization: Bearer TOKEN` to every request.
    pub fn interceptor(&self) -> Bearer {
        Bearer(self.bearer.clone())
    }
}

fn bearer(token: &str) -> Result<MetadataValue<Ascii>> {
    if !token.bytes().all(|b| b.is_ascii_graphic()) {
        bail!("the token must be printable ASCII without spaces");
    }
    let mut value: MetadataValue<Ascii> = format!("Bearer {token}")
        .parse()
        .context("the token is not a valid metadata value")?;
    value.set_sensitive(true);
    Ok(value)
}

/// Adds the bearer token, if any, to each request.
#[derive(Clone)]
pub struct Bearer(Option<MetadataValue<Ascii>>);

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(value) = &self.0 {
            req.metadata_mut().insert("authorization", value.clone());
        }
        Ok(req)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::service::Interceptor;

    #[test]
    fn the_token_file_gives_the_bearer_metadata_and_debug_hides_it() {
        let path = std::env::temp_dir().join(format!("battery-cred-{}.token", std::process::id()));
        std::fs::write(&path, "s3cret-token-0123\n").unwrap();
        let creds = Credentials::load(&CredentialFlags {
            tls_ca: None,
            token_file: Some(path.clone()),
        })
        .unwrap();
        std::fs::remove_file(&path).unwrap();
        assert!(!format!("{creds:?}").contains("s3cret"));
        let req = creds.interceptor().call(Request::new(())).unwrap();
        assert_eq!(
            req.metadata().get("authorization").unwrap(),
            "Bearer s3cret-token-0123"
        );
    }

    #[test]
    fn an_empty_token_file_is_an_error_naming_it() {
        let path = std::env::temp_dir().join(format!("battery-cred-{}.empty", std::process::id()));
        std::fs::write(&path, "\n").unwrap();
        let e = Credentials::load(&CredentialFlags {
            tls_ca: None,
            token_file: Some(path.clone()),
        })
        .unwrap_err()
        .to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(
            e.contains("holds no token") && e.contains(&path.display().to_string()),
            "{e}"
        );
    }
}

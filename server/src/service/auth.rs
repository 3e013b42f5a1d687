//! Who is calling: the token file of `serve --tokens`, bearer-token checks in constant time,
//! and the [`Caller`] that every `battery.v1` request carries as a request extension.
//!
//! Only `battery.v1.PlantService` is behind the check: health and reflection stay open.

use super::status;
use anyhow::{bail, Context, Result};
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::sync::Arc;
use subtle::ConstantTimeEq;
use tonic::{Request, Status};

/// Shortest token the file may hold, characters: a guessable token is no token.
pub const MIN_TOKEN_CHARS: usize = 16;

/// The owner of requests made without `--tokens` (every client is trusted).
pub const ANONYMOUS: &str = "anonymous";

/// What one caller (token) may hold at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quota {
    /// Most cells over the caller's packs.
    pub max_cells: usize,
    /// Most packs.
    pub max_packs: usize,
}

/// Who made a request, and what they may hold; packs belong to `name`.
#[derive(Debug, Clone, PartialEq)]
pub struct Caller {
    /// The token's name from the token file (a label for logs and metrics).
    pub name: Arc<str>,
    /// Cells and packs this caller may hold at once.
    pub quota: Quota,
}

/// One line of the token file.
#[derive(Clone, PartialEq)]
struct Entry {
    caller: Caller,
    token: String,
}

/// How requests to `battery.v1` are admitted: by token, or all as [`ANONYMOUS`].
#[derive(Clone)]
pub struct Auth(Admission);

#[derive(Clone)]
enum Admission {
    /// Every request is the anonymous caller (no `--tokens`).
    Open(Caller),
    /// A request must carry one of these tokens.
    Tokens(Arc<[Entry]>),
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print a token.
        match &self.0 {
            Admission::Open(c) => f.debug_tuple("Open").field(c).finish(),
            Admission::Tokens(t) => f
                .debug_tuple("Tokens")
                .field(&t.iter().map(|e| &e.caller).collect::<Vec<_>>())
                .finish(),
        }
    }
}

impl Auth {
    /// Admits every request as the anonymous caller with `quota`.
    pub fn open(quota: Quota) -> Self {
        Auth(Admission::Open(Caller {
            name: ANONYMOUS.into(),
            quota,
        }))
    }

    /// Reads the token file at `path`; `default_quota` holds for lines without their own.
    ///
    /// A file that group or others may read is refused: its tokens are already out.
    pub fn from_file(path: &Path, default_quota: Quota) -> Result<Self> {
        let mode = std::fs::metadata(path)
            .with_context(|| format!("cannot read the token file {}", path.display()))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            bail!(
                "the token file {} has mode {:04o}: group or others may read it; \
                 make it private with `chmod 600 {}`",
                path.display(),
                mode & 0o7777,
                path.display()
            );
        }
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the token file {}", path.display()))?;
        Self::parse(&text, default_quota).with_context(|| format!("token file {}", path.display()))
    }

    /// Parses token file text: lines `NAME TOKEN [cells=N] [packs=N]`; `#` starts a comment.
    pub fn parse(text: &str, default_quota: Quota) -> Result<Self> {
        let mut entries: Vec<Entry> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line_no = i + 1;
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let entry =
                parse_line(line, default_quota).with_context(|| format!("line {line_no}"))?;
            if entries.iter().any(|e| e.caller.name == entry.caller.name) {
                bail!(
                    "line {line_no}: the name `{}` is given twice",
                    entry.caller.name
                );
            }
            if entries.iter().any(|e| e.token == entry.token) {
                bail!("line {line_no}: this token is already given to another name");
            }
            entries.push(entry);
        }
        if entries.is_empty() {
            bail!("no tokens (lines `NAME TOKEN [cells=N] [packs=N]`)");
        }
        Ok(Auth(Admission::Tokens(entries.into())))
    }

    /// The names in the token file (none when open).
    pub fn names(&self) -> Vec<Arc<str>> {
        match &self.0 {
            Admission::Open(_) => Vec::new(),
            Admission::Tokens(t) => t.iter().map(|e| e.caller.name.clone()).collect(),
        }
    }

    /// The caller of a request with these headers; UNAUTHENTICATED without a valid token.
    pub fn caller(&self, metadata: &tonic::metadata::MetadataMap) -> Result<Caller, Status> {
        let entries = match &self.0 {
            Admission::Open(caller) => return Ok(caller.clone()),
            Admission::Tokens(entries) => entries,
        };
        let header = metadata.get("authorization").ok_or_else(|| {
            status::unauthenticated("no token: send the metadata `authorization: Bearer <token>`")
        })?;
        let presented = header.as_bytes().strip_prefix(b"Bearer ").ok_or_else(|| {
            status::unauthenticated("the authorization metadata is not `Bearer <token>`")
        })?;
        // Compare with every token, without an early exit, so that timing tells nothing.
        let mut found = None;
        for entry in entries.iter() {
            if bool::from(entry.token.as_bytes().ct_eq(presented)) {
                found = Some(entry);
            }
        }
        found
            .map(|e| e.caller.clone())
            .ok_or_else(|| status::unauthenticated("the token is not valid"))
    }

    /// The interceptor that puts the [`Caller`] into each request's extensions.
    pub fn interceptor(self) -> impl tonic::service::Interceptor + Clone {
        move |mut req: Request<()>| {
            let caller = self.caller(req.metadata())?;
            req.extensions_mut().insert(caller);
            Ok(req)
        }
    }
}

fn parse_line(line: &str, default_quota: Quota) -> Result<Entry> {
    let mut words = line.split_whitespace();
    let (Some(name), Some(token)) = (words.next(), words.next()) else {
        bail!("expected `NAME TOKEN [cells=N] [packs=N]`");
    };
    if token.chars().count() < MIN_TOKEN_CHARS {
        bail!("the token of `{name}` is shorter than {MIN_TOKEN_CHARS} characters");
    }
    if !token.bytes().all(|b| b.is_ascii_graphic()) {
        bail!("the token of `{name}` must be printable ASCII");
    }
    let mut quota = default_quota;
    for setting in words {
        let (key, value) = setting
            .split_once('=')
            .with_context(|| format!("`{setting}`: expected cells=N or packs=N"))?;
        let n: usize = value
            .parse()
            .with_context(|| format!("`{setting}`: {value:?} is not a count"))?;
        match key {
            "cells" => quota.max_cells = n,
            "packs" => quota.max_packs = n,
            _ => bail!("`{setting}`: unknown setting {key:?} (cells=N or packs=N)"),
        }
    }
    Ok(Entry {
        caller: Caller {
            name: name.into(),
            quota,
        },
        token: token.to_string(),
    })
}

/// The caller that the interceptor put on `req`.
pub fn caller_of<T>(req: &Request<T>) -> Result<Caller, Status> {
    req.extensions()
        .get::<Caller>()
        .cloned()
        .ok_or_else(|| status::unauthenticated("the request was not authenticated"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::metadata::MetadataMap;

    const QUOTA: Quota = Quota {
        max_cells: 100,
        max_packs: 3,
    };

    fn bearer(token: &str) -> MetadataMap {
        let mut m = MetadataMap::new();
        m.insert("authorization", format!("Bearer {token}").parse().unwrap());
        m
    }

    #[test]
    fn lines_give_names_tokens_and_quotas() {
        let auth = Auth::parse(
            "# team\nalice aaaaaaaaaaaaaaaa1 cells=8 packs=1\n\nbob bbbbbbbbbbbbbbbb2 # default quota\n",
            QUOTA,
        )
        .unwrap();
        let alice = auth.caller(&bearer("aaaaaaaaaaaaaaaa1")).unwrap();
        assert_eq!(&*alice.name, "alice");
        assert_eq!(
            alice.quota,
            Quota {
                max_cells: 8,
                max_packs: 1
            }
        );
        let bob = auth.caller(&bearer("bbbbbbbbbbbbbbbb2")).unwrap();
        assert_eq!((&*bob.name, bob.quota), ("bob", QUOTA));
        assert!(
            !format!("{auth:?}").contains("aaaa"),
            "Debug prints a token"
        );
    }

    #[test]
    fn missing_wrong_or_malformed_tokens_are_unauthenticated() {
        let auth = Auth::parse("alice aaaaaaaaaaaaaaaa1\n", QUOTA).unwrap();
        for m in [
            MetadataMap::new(),
            bearer("aaaaaaaaaaaaaaaa"),
            bearer("aaaaaaaaaaaaaaaa12"),
            bearer(""),
        ] {
            let e = auth.caller(&m).unwrap_err();
            assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e:?}");
        }
        let mut basic = MetadataMap::new();
        basic.insert("authorization", "Basic aaaaaaaaaaaaaaaa1".parse().unwrap());
        assert_eq!(
            auth.caller(&basic).unwrap_err().code(),
            tonic::Code::Unauthenticated
        );
    }

    #[test]
    fn open_admits_everyone_as_anonymous() {
        let c = Auth::open(QUOTA).caller(&MetadataMap::new()).unwrap();
        assert_eq!((&*c.name, c.quota), (ANONYMOUS, QUOTA));
    }

    #[test]
    fn bad_files_say_which_line_and_why() {
        for (text, says) in [
            ("", "no tokens"),
            ("alice\n", "line 1"),
            ("alice short\n", "shorter than 16"),
            ("a aaaaaaaaaaaaaaaa1\na bbbbbbbbbbbbbbbb2\n", "given twice"),
            (
                "a aaaaaaaaaaaaaaaa1\nb aaaaaaaaaaaaaaaa1\n",
                "already given",
            ),
            ("a aaaaaaaaaaaaaaaa1 cells=x\n", "not a count"),
            ("a aaaaaaaaaaaaaaaa1 gpus=1\n", "unknown setting"),
        ] {
            let e = format!("{:#}", Auth::parse(text, QUOTA).unwrap_err());
            assert!(e.contains(says), "{text:?} gave {e:?}");
        }
    }

    #[test]
    fn a_file_others_can_read_is_refused_with_its_mode() {
        let path = std::env::temp_dir().join(format!("battery-auth-{}.tokens", std::process::id()));
        std::fs::write(&path, "alice aaaaaaaaaaaaaaaa1\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Auth::from_file(&path, QUOTA).unwrap_err().to_string();
        assert!(
            e.contains("0644") && e.contains(&path.display().to_string()),
            "{e}"
        );
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(Auth::from_file(&path, QUOTA).unwrap().names().len(), 1);
        std::fs::remove_file(&path).unwrap();
    }
}

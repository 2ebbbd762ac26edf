//! The shared-secret tokens: clients send `authorization: Bearer TOKEN` on
//! every call; the coordinator compares it in constant time. A token is
//! never logged: [`Token`]'s `Debug` prints `Token(***)`.
//!
//! A coordinator has one token for both services (`--token-file`), or two:
//! the user token for the `Sweeps` service (submit, cancel, status, pull,
//! ...) and a worker token (`--worker-token-file`) for the `Workers`
//! service (register, lease, upload, complete, fail, heartbeat). With two,
//! each admits only its own service; the other one is refused with
//! PERMISSION_DENIED naming the token needed, so a worker node's token can
//! neither submit nor cancel, and a user's cannot upload samples.

use tonic::metadata::MetadataValue;
use tonic::{Request, Status};

/// A shared secret.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(***)")
    }
}

/// Why a token could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TokenError(pub String);

impl std::fmt::Display for TokenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for TokenError {}

impl Token {
    /// A token from text (surrounding whitespace trimmed). It must be 16 to
    /// 4096 visible ASCII characters.
    pub fn new(text: &str) -> Result<Self, TokenError> {
        let t = text.trim();
        if t.len() < 16 || t.len() > 4096 || !t.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(TokenError(format!(
                "a token must be 16 to 4096 visible ASCII characters (found {} characters)",
                t.len()
            )));
        }
        Ok(Token(t.to_string()))
    }

    /// Reads `--token-file` if given, else the `GRANFLUX_TOKEN` variable;
    /// `None` when neither is set.
    pub fn from_file_or_env(file: Option<&std::path::Path>) -> Result<Option<Self>, TokenError> {
        Token::read(file, "--token-file", "GRANFLUX_TOKEN")
    }

    /// The worker token: reads `--worker-token-file` if given, else the
    /// `GRANFLUX_WORKER_TOKEN` variable; `None` when neither is set.
    pub fn worker_from_file_or_env(file: Option<&std::path::Path>) -> Result<Option<Self>, TokenError> {
        Token::read(file, "--worker-token-file", "GRANFLUX_WORKER_TOKEN")
    }

    fn read(file: Option<&std::path::Path>, flag: &str, var: &str) -> Result<Option<Self>, TokenError> {
        if let Some(path) = file {
            let text =
                std::fs::read_to_string(path).map_err(|e| TokenError(format!("{flag} {}: {e}", path.display())))?;
            return Token::new(&text).map(Some).map_err(|e| TokenError(format!("{flag} {}: {e}", path.display())));
        }
        match std::env::var(var) {
            Ok(v) if !v.is_empty() => Token::new(&v).map(Some).map_err(|e| TokenError(format!("{var}: {e}"))),
            _ => Ok(None),
        }
    }

    fn matches(&self, presented: &[u8]) -> bool {
        // Constant time in the content (the length is not secret).
        crate::wire::same_secret(presented, self.0.as_bytes())
    }
}

/// Client side: adds the bearer token (if any) to every request.
#[derive(Debug, Clone, Default)]
pub struct BearerToken(Option<MetadataValue<tonic::metadata::Ascii>>);

impl BearerToken {
    /// An interceptor sending `token`, or nothing.
    pub fn new(token: Option<&Token>) -> Self {
        BearerToken(token.map(|t| format!("Bearer {}", t.0).parse().expect("tokens are visible ASCII")))
    }
}

impl tonic::service::Interceptor for BearerToken {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// What the Sweeps service tells a caller showing the worker token.
const WORKER_TOKEN_ON_SWEEPS: &str = "this is the worker token (--worker-token-file): it admits only the workers' \
     calls (register, lease, upload, complete, fail, heartbeat); submit, cancel, retry, status, pull and the other \
     user calls need the user token (--token-file or GRANFLUX_TOKEN)";

/// What the Workers service tells a caller showing the user token.
const USER_TOKEN_ON_WORKERS: &str = "this is the user token (--token-file): it admits only the user calls (submit, \
     cancel, status, pull, ...); register, lease, upload, complete, fail and heartbeat need the worker token \
     (granflux worker --worker-token-file or GRANFLUX_WORKER_TOKEN)";

/// Server side: with a token configured, refuses calls that do not carry
/// it; the other service's token (when the coordinator has two) gets
/// PERMISSION_DENIED saying which token is needed.
#[derive(Debug, Clone, Default)]
pub struct RequireToken {
    accept: Option<Token>,
    /// The other service's token and what to tell its holder.
    other: Option<(Token, &'static str)>,
    /// The flag and variable that give the accepted token, for messages.
    source: &'static str,
}

impl RequireToken {
    /// Checks calls against `token` (no check when `None`).
    pub fn new(token: Option<Token>) -> Self {
        RequireToken { accept: token, other: None, source: "--token-file or GRANFLUX_TOKEN" }
    }

    /// The `Sweeps` service's check: the user token. A separate worker
    /// token is refused with PERMISSION_DENIED.
    pub fn for_sweeps(user: Option<Token>, worker: Option<Token>) -> Self {
        RequireToken { other: worker.map(|w| (w, WORKER_TOKEN_ON_SWEEPS)), ..RequireToken::new(user) }
    }

    /// The `Workers` service's check: the worker token when there is one
    /// (the user token is then refused with PERMISSION_DENIED), else the
    /// one token.
    pub fn for_workers(user: Option<Token>, worker: Option<Token>) -> Self {
        match worker {
            None => RequireToken::new(user),
            Some(w) => RequireToken {
                accept: Some(w),
                other: user.map(|u| (u, USER_TOKEN_ON_WORKERS)),
                source: "--worker-token-file or GRANFLUX_WORKER_TOKEN",
            },
        }
    }
}

impl tonic::service::Interceptor for RequireToken {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        let Some(token) = &self.accept else { return Ok(req) };
        let presented = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::as_bytes);
        match presented {
            Some(p) if token.matches(p) => Ok(req),
            Some(p) => match &self.other {
                Some((other, why)) if other.matches(p) => Err(Status::permission_denied(*why)),
                _ => Err(Status::unauthenticated("invalid token")),
            },
            None => Err(Status::unauthenticated(format!("this coordinator requires a token ({})", self.source))),
        }
    }
}

/// An endpoint for `url` (`http://` or `https://`); `https` needs the CA
/// certificate (PEM) that signed the coordinator's certificate.
pub fn endpoint(url: &str, ca_pem: Option<&[u8]>) -> Result<tonic::transport::Endpoint, String> {
    let ep = tonic::transport::Endpoint::from_shared(url.to_string()).map_err(|e| format!("not a URL ({e})"))?;
    let ep = ep.connect_timeout(std::time::Duration::from_secs(5)).tcp_nodelay(true);
    if url.starts_with("https://") {
        let ca = ca_pem.ok_or("an https:// coordinator needs --ca-cert (the CA that signed its certificate)")?;
        let tls = tonic::transport::ClientTlsConfig::new().ca_certificate(tonic::transport::Certificate::from_pem(ca));
        ep.tls_config(tls).map_err(|e| format!("TLS configuration: {e}"))
    } else if url.starts_with("http://") {
        Ok(ep)
    } else {
        Err("must start with http:// or https://".into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::service::Interceptor;

    #[test]
    fn tokens_are_checked_and_never_printed() {
        let t = Token::new("  correct-horse-battery-staple\n").unwrap();
        assert_eq!(format!("{t:?}"), "Token(***)");
        assert!(Token::new("short").is_err());
        let mut require = RequireToken::new(Some(t.clone()));
        let mut good = BearerToken::new(Some(&t));
        let mut bad = BearerToken::new(Some(&Token::new("wrong-horse-battery-staple").unwrap()));
        assert!(require.call(good.call(Request::new(())).unwrap()).is_ok());
        assert_eq!(require.call(bad.call(Request::new(())).unwrap()).unwrap_err().code(), tonic::Code::Unauthenticated);
        assert_eq!(require.call(Request::new(())).unwrap_err().code(), tonic::Code::Unauthenticated);
        assert!(RequireToken::new(None).call(Request::new(())).is_ok());
    }

    #[test]
    fn with_two_tokens_each_admits_only_its_service() {
        let user = Token::new("user-token-0123456789").unwrap();
        let worker = Token::new("worker-token-0123456789").unwrap();
        let (mut sweeps, mut workers) = (
            RequireToken::for_sweeps(Some(user.clone()), Some(worker.clone())),
            RequireToken::for_workers(Some(user.clone()), Some(worker.clone())),
        );
        let with = |t: &Token| BearerToken::new(Some(t)).call(Request::new(())).unwrap();
        assert!(sweeps.call(with(&user)).is_ok());
        assert!(workers.call(with(&worker)).is_ok());
        let e = sweeps.call(with(&worker)).unwrap_err();
        assert_eq!(e.code(), tonic::Code::PermissionDenied);
        assert!(e.message().contains("worker token") && e.message().contains("--token-file"), "{}", e.message());
        let e = workers.call(with(&user)).unwrap_err();
        assert_eq!(e.code(), tonic::Code::PermissionDenied);
        assert!(e.message().contains("--worker-token-file"), "{}", e.message());
        let stranger = Token::new("stranger-token-0123456789").unwrap();
        assert_eq!(workers.call(with(&stranger)).unwrap_err().code(), tonic::Code::Unauthenticated);
        let e = workers.call(Request::new(())).unwrap_err();
        assert!(e.message().contains("GRANFLUX_WORKER_TOKEN"), "{}", e.message());
        // One token: it admits both services, as before.
        let mut one = RequireToken::for_workers(Some(user.clone()), None);
        assert!(one.call(with(&user)).is_ok());
        assert!(RequireToken::for_sweeps(Some(user.clone()), None).call(with(&user)).is_ok());
    }
}

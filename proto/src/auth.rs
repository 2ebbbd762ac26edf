//! The shared-secret token: clients send `authorization: Bearer TOKEN` on
//! every call; the coordinator compares it in constant time. The token is
//! never logged: [`Token`]'s `Debug` prints `Token(***)`.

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
        if let Some(path) = file {
            let text = std::fs::read_to_string(path)
                .map_err(|e| TokenError(format!("--token-file {}: {e}", path.display())))?;
            return Token::new(&text)
                .map(Some)
                .map_err(|e| TokenError(format!("--token-file {}: {e}", path.display())));
        }
        match std::env::var("GRANFLUX_TOKEN") {
            Ok(v) if !v.is_empty() => Token::new(&v).map(Some).map_err(|e| TokenError(format!("GRANFLUX_TOKEN: {e}"))),
            _ => Ok(None),
        }
    }

    fn matches(&self, presented: &[u8]) -> bool {
        let mine = self.0.as_bytes();
        // Constant time in the content (the length is not secret).
        if presented.len() != mine.len() {
            return false;
        }
        presented.iter().zip(mine).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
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

/// Server side: with a token configured, refuses calls that do not carry it.
#[derive(Debug, Clone, Default)]
pub struct RequireToken(Option<Token>);

impl RequireToken {
    /// Checks calls against `token` (no check when `None`).
    pub fn new(token: Option<Token>) -> Self {
        RequireToken(token)
    }
}

impl tonic::service::Interceptor for RequireToken {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        let Some(token) = &self.0 else { return Ok(req) };
        let presented = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::as_bytes);
        match presented {
            Some(p) if token.matches(p) => Ok(req),
            Some(_) => Err(Status::unauthenticated("invalid token")),
            None => Err(Status::unauthenticated("this coordinator requires a token (--token-file or GRANFLUX_TOKEN)")),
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
}

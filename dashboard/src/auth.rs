//! Who may read the dashboard. Without a token configured everyone on the
//! (loopback) listener may, but only under a loopback `Host` name, so a
//! web page elsewhere cannot read it through DNS rebinding. With a token,
//! a request carries it as `authorization: Bearer TOKEN` (scripts,
//! Prometheus) or carries the cookie a login with it set (browsers). The
//! token is checked by the same constant-time comparison as gRPC's
//! (`granflux_proto::auth::RequireToken`); a session is a random 128-bit
//! id known only to this process, so the cookie never holds the token.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use axum::http::{HeaderMap, header};
use granflux_proto::auth::{RequireToken, Token};
use tonic::service::Interceptor;

/// The session cookie's name.
pub const COOKIE: &str = "granflux_session";

/// How long a login lasts.
pub const SESSION_LIFETIME: Duration = Duration::from_secs(12 * 3600);

/// Most sessions kept (the oldest go first).
const MAX_SESSIONS: usize = 1000;

/// The dashboard's access rule.
#[derive(Debug)]
pub struct Auth {
    token: Option<Token>,
    sessions: Mutex<HashMap<String, Instant>>,
}

/// The verdict on a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Serve it.
    Allowed,
    /// No (or a wrong) token or session: log in first.
    NeedsLogin,
    /// No token configured and a `Host` that is not a loopback name.
    ForeignHost,
}

impl Auth {
    /// Checks requests against `token` (or against the Host rule alone).
    pub fn new(token: Option<Token>) -> Self {
        Auth { token, sessions: Mutex::new(HashMap::new()) }
    }

    /// True when a token is required.
    pub fn required(&self) -> bool {
        self.token.is_some()
    }

    /// True when `presented` is the token.
    pub fn token_matches(&self, presented: &str) -> bool {
        let Some(token) = &self.token else { return true };
        let Ok(value) = format!("Bearer {presented}").parse() else { return false };
        let mut req = tonic::Request::new(());
        req.metadata_mut().insert("authorization", value);
        RequireToken::new(Some(token.clone())).call(req).is_ok()
    }

    /// The verdict on a request with these headers.
    pub fn check(&self, headers: &HeaderMap) -> Access {
        if self.token.is_none() {
            let host = headers.get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
            return if loopback_host(host) { Access::Allowed } else { Access::ForeignHost };
        }
        let bearer =
            headers.get(header::AUTHORIZATION).and_then(|h| h.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "));
        if bearer.is_some_and(|b| self.token_matches(b)) {
            return Access::Allowed;
        }
        let now = Instant::now();
        let sessions = self.sessions.lock().unwrap_or_else(|e| e.into_inner());
        let ok =
            cookies(headers).any(|(k, v)| k == COOKIE && sessions.get(v).is_some_and(|t| now < *t + SESSION_LIFETIME));
        if ok { Access::Allowed } else { Access::NeedsLogin }
    }

    /// A new session id when `presented` is the token.
    pub fn login(&self, presented: &str) -> Option<String> {
        if !self.token_matches(presented.trim()) {
            return None;
        }
        let id: [u8; 16] = rand::random();
        let id: String = id.iter().map(|b| format!("{b:02x}")).collect();
        let mut sessions = self.sessions.lock().unwrap_or_else(|e| e.into_inner());
        let now = Instant::now();
        sessions.retain(|_, t| now < *t + SESSION_LIFETIME);
        if sessions.len() >= MAX_SESSIONS
            && let Some(oldest) = sessions.iter().min_by_key(|(_, t)| **t).map(|(k, _)| k.clone())
        {
            sessions.remove(&oldest);
        }
        sessions.insert(id.clone(), now);
        Some(id)
    }
}

fn cookies(headers: &HeaderMap) -> impl Iterator<Item = (&str, &str)> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
}

/// `127.0.0.1:8080`, `localhost`, `[::1]:80` and the like.
fn loopback_host(host: &str) -> bool {
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host, |(h, _)| h)
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(k.clone(), HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn without_a_token_only_loopback_host_names_are_served() {
        let a = Auth::new(None);
        for host in ["127.0.0.1:8080", "localhost:1", "[::1]:80", "127.0.0.2"] {
            assert_eq!(a.check(&headers(&[(header::HOST, host)])), Access::Allowed, "{host}");
        }
        for host in ["evil.example:8080", "10.0.0.1:80", ""] {
            assert_eq!(a.check(&headers(&[(header::HOST, host)])), Access::ForeignHost, "{host}");
        }
    }

    #[test]
    fn with_a_token_a_bearer_header_or_a_login_session_is_needed() {
        let a = Auth::new(Some(Token::new("correct-horse-battery-staple").unwrap()));
        assert_eq!(a.check(&headers(&[(header::HOST, "127.0.0.1")])), Access::NeedsLogin);
        let good = [(header::AUTHORIZATION, "Bearer correct-horse-battery-staple")];
        assert_eq!(a.check(&headers(&good)), Access::Allowed);
        let bad = [(header::AUTHORIZATION, "Bearer wrong-horse-battery-staple")];
        assert_eq!(a.check(&headers(&bad)), Access::NeedsLogin);
        assert_eq!(a.login("wrong-horse-battery-staple"), None);
        let id = a.login("correct-horse-battery-staple\n").unwrap();
        assert_eq!(id.len(), 32);
        let cookie = format!("theme=dark; {COOKIE}={id}");
        assert_eq!(a.check(&headers(&[(header::COOKIE, &cookie)])), Access::Allowed);
        let forged = format!("{COOKIE}=00000000000000000000000000000000");
        assert_eq!(a.check(&headers(&[(header::COOKIE, &forged)])), Access::NeedsLogin);
    }
}

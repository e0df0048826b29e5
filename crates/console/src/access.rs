//! Who may talk to the console. Every request must name this server in its `Host` header: the
//! bound address, the address the connection reached, or a loopback name (`localhost`,
//! `127.0.0.1`, `[::1]`) at the bound port. A DNS-rebinding page sends its own name there, so
//! it reads nothing. A request that carries an `Origin` (a browser sends one with every
//! WebSocket upgrade, a cross-site fetch or a form post) must come from `http://` one of those
//! hosts, or from an origin listed with `--allow-origin`: no other web page can open or drive
//! a session. A request without `Origin` is not from a web page's script (a browser cannot
//! leave it out of a WebSocket upgrade): command-line clients and tests are let in.

use axum::http::{header, HeaderMap, StatusCode};
use std::net::{IpAddr, SocketAddr};
use thiserror::Error;

/// Why a request was turned away; the text is the one-line body of the answer.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum Denied {
    #[error("no Host header")]
    NoHost,
    #[error("more than one Host header")]
    ManyHosts,
    #[error("Host {0:?} is not this console (use http://localhost:{1}/ or http://127.0.0.1:{1}/)")]
    ForeignHost(String, u16),
    #[error("Origin {0:?} may not use this console (see --allow-origin)")]
    ForeignOrigin(String),
}

impl Denied {
    /// The status code of the answer: 400 for a request without a usable `Host`, else 403.
    pub fn status(&self) -> StatusCode {
        match self {
            Denied::NoHost | Denied::ManyHosts => StatusCode::BAD_REQUEST,
            Denied::ForeignHost(..) | Denied::ForeignOrigin(_) => StatusCode::FORBIDDEN,
        }
    }
}

/// Why an `--allow-origin` value is not an origin.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum OriginError {
    #[error("--allow-origin {0:?}: an origin is scheme://host[:port], e.g. http://localhost:3000")]
    Shape(String),
    #[error("--allow-origin {0:?}: the scheme must be http or https")]
    Scheme(String),
    #[error("--allow-origin {0:?}: the port must be a number from 1 to 65535")]
    Port(String),
}

/// An origin as browsers send it (`scheme://host[:port]`, lower case, no path), checked and
/// normalized: the scheme and host lower-cased, a trailing `/` dropped, the default port of
/// the scheme (80, 443) left out.
pub fn parse_origin(text: &str) -> Result<String, OriginError> {
    let shape = || OriginError::Shape(text.to_string());
    let t = text.trim();
    let t = t.strip_suffix('/').unwrap_or(t);
    let (scheme, rest) = t.split_once("://").ok_or_else(shape)?;
    let scheme = scheme.to_ascii_lowercase();
    let default_port = match scheme.as_str() {
        "http" => 80,
        "https" => 443,
        _ => return Err(OriginError::Scheme(text.to_string())),
    };
    if rest.is_empty()
        || !rest
            .bytes()
            .all(|c| c.is_ascii_alphanumeric() || b"-.:[]_".contains(&c))
    {
        return Err(shape());
    }
    // The port is after the last ':' outside an IPv6 literal's brackets.
    let (host, port) = match rest.rfind(':') {
        Some(i) if !rest[i..].contains(']') => (&rest[..i], Some(&rest[i + 1..])),
        _ => (rest, None),
    };
    let bracketed = host.starts_with('[') && host.ends_with(']');
    if host.is_empty() || host.contains(':') && !bracketed || host.contains(['[', ']']) && !bracketed {
        return Err(shape());
    }
    let host = host.to_ascii_lowercase();
    match port {
        None => Ok(format!("{scheme}://{host}")),
        Some(p) => match p.parse::<u16>() {
            Ok(0) | Err(_) => Err(OriginError::Port(text.to_string())),
            Ok(p) if p == default_port => Ok(format!("{scheme}://{host}")),
            Ok(p) => Ok(format!("{scheme}://{host}:{p}")),
        },
    }
}

/// The `Host` and `Origin` rules of one server.
#[derive(Debug, Clone)]
pub struct Access {
    bound: SocketAddr,
    /// Accepted `Host` values at the bound port besides the connection's own address.
    hosts: Vec<String>,
    /// Origins listed with `--allow-origin` (normalized by [`parse_origin`]).
    origins: Vec<String>,
}

/// `ip:port` as it appears in a `Host` header (IPv6 in brackets, IPv4-mapped as IPv4); the
/// port left out when it is 80, as browsers do.
fn authority(ip: IpAddr, port: u16) -> String {
    let ip = ip.to_canonical();
    let host = match ip {
        IpAddr::V4(a) => a.to_string(),
        IpAddr::V6(a) => format!("[{a}]"),
    };
    if port == 80 {
        host
    } else {
        format!("{host}:{port}")
    }
}

impl Access {
    /// The rules of a server bound to `bound` that also lets in pages of `origins` (already
    /// normalized; see [`parse_origin`]).
    pub fn new(bound: SocketAddr, origins: &[String]) -> Access {
        let port = bound.port();
        let mut hosts = vec![authority(bound.ip(), port)];
        let local = |h: &str| {
            if port == 80 {
                h.to_string()
            } else {
                format!("{h}:{port}")
            }
        };
        for h in ["localhost", "127.0.0.1", "[::1]"] {
            hosts.push(local(h));
        }
        if port == 80 {
            // Some clients write the default port anyway.
            let explicit: Vec<String> = hosts.iter().map(|h| format!("{h}:80")).collect();
            hosts.extend(explicit);
        }
        hosts.sort();
        hosts.dedup();
        Access {
            bound,
            hosts,
            origins: origins.to_vec(),
        }
    }

    /// Is `host` (lower case) one of this server's names, for a connection that reached `local`?
    fn is_own(&self, host: &str, local: SocketAddr) -> bool {
        if self.hosts.iter().any(|h| h == host) {
            return true;
        }
        // The address the connection reached (a server on 0.0.0.0 is reached on one of the
        // machine's addresses), at the bound port: an IP literal a rebinding page cannot send.
        let port = self.bound.port();
        let own = authority(local.ip(), port);
        local.port() == port && (host == own || port == 80 && host.strip_suffix(":80") == Some(own.as_str()))
    }

    /// Checks the request's `Host` and, when present, its `Origin`; `local` is the address the
    /// connection reached.
    pub fn check(&self, headers: &HeaderMap, local: SocketAddr) -> Result<(), Denied> {
        let mut all = headers.get_all(header::HOST).iter();
        let host = all.next().ok_or(Denied::NoHost)?;
        if all.next().is_some() {
            return Err(Denied::ManyHosts);
        }
        let host = host.to_str().map(str::to_ascii_lowercase).unwrap_or_default();
        if !self.is_own(&host, local) {
            return Err(Denied::ForeignHost(clip(&host), self.bound.port()));
        }
        let mut origins = headers.get_all(header::ORIGIN).iter();
        match (origins.next(), origins.next()) {
            (None, _) => Ok(()),
            (Some(o), None) => {
                let text = o.to_str().unwrap_or("");
                let lower = text.to_ascii_lowercase();
                let own = lower.strip_prefix("http://").is_some_and(|h| self.is_own(h, local));
                if own || self.origins.contains(&lower) {
                    Ok(())
                } else {
                    Err(Denied::ForeignOrigin(clip(text)))
                }
            }
            (Some(o), Some(_)) => Err(Denied::ForeignOrigin(clip(o.to_str().unwrap_or("")))),
        }
    }
}

/// At most 100 characters of a header value, for an error message.
fn clip(s: &str) -> String {
    s.chars().take(100).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(host: Option<&str>, origin: Option<&str>) -> HeaderMap {
        let mut h = HeaderMap::new();
        if let Some(v) = host {
            h.insert(header::HOST, HeaderValue::from_str(v).unwrap());
        }
        if let Some(v) = origin {
            h.insert(header::ORIGIN, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn only_this_servers_names_and_origins_are_let_in() {
        let bound: SocketAddr = "127.0.0.1:8050".parse().unwrap();
        let a = Access::new(bound, &[parse_origin("http://tools.example:3000").unwrap()]);
        let ok = |h: &str, o: Option<&str>| a.check(&headers(Some(h), o), bound);
        for h in ["127.0.0.1:8050", "localhost:8050", "LOCALHOST:8050", "[::1]:8050"] {
            assert_eq!(ok(h, None), Ok(()), "{h}");
            assert_eq!(ok(h, Some(&format!("http://{h}"))), Ok(()), "{h}");
        }
        assert_eq!(ok("localhost:8050", Some("http://tools.example:3000")), Ok(()));
        for h in [
            "evil.example:8050",
            "localhost:8051",
            "localhost",
            "127.0.0.1",
            "localhost.:8050",
            "",
        ] {
            assert!(matches!(ok(h, None), Err(Denied::ForeignHost(..))), "{h}");
        }
        for o in [
            "http://evil.example",
            "null",
            "https://localhost:8050",
            "http://localhost:8051",
        ] {
            let e = ok("localhost:8050", Some(o)).unwrap_err();
            assert_eq!(e.status(), StatusCode::FORBIDDEN);
            assert!(e.to_string().contains("--allow-origin"), "{e}");
        }
        assert_eq!(a.check(&headers(None, None), bound), Err(Denied::NoHost));
        // A server on every address is reached at one of them.
        let any: SocketAddr = "0.0.0.0:8050".parse().unwrap();
        let lan: SocketAddr = "192.168.1.5:8050".parse().unwrap();
        let a = Access::new(any, &[]);
        assert_eq!(
            a.check(&headers(Some("192.168.1.5:8050"), Some("http://192.168.1.5:8050")), lan),
            Ok(())
        );
        assert!(a.check(&headers(Some("192.168.1.6:8050"), None), lan).is_err());
        let mapped: SocketAddr = "[::ffff:192.168.1.5]:8050".parse().unwrap();
        assert_eq!(a.check(&headers(Some("192.168.1.5:8050"), None), mapped), Ok(()));
        // Port 80 goes without a port number.
        let a = Access::new("127.0.0.1:80".parse().unwrap(), &[]);
        let b: SocketAddr = "127.0.0.1:80".parse().unwrap();
        assert_eq!(
            a.check(&headers(Some("localhost"), Some("http://localhost")), b),
            Ok(())
        );
        assert_eq!(a.check(&headers(Some("localhost:80"), None), b), Ok(()));
    }

    #[test]
    fn origins_are_normalized_and_bad_ones_refused() {
        assert_eq!(parse_origin("http://LocalHost:3000/").unwrap(), "http://localhost:3000");
        assert_eq!(parse_origin("https://x.example:443").unwrap(), "https://x.example");
        assert_eq!(parse_origin("http://[::1]:9000").unwrap(), "http://[::1]:9000");
        assert_eq!(parse_origin("http://[::1]").unwrap(), "http://[::1]");
        assert!(matches!(parse_origin("ftp://x"), Err(OriginError::Scheme(_))));
        assert!(matches!(parse_origin("http://x:0"), Err(OriginError::Port(_))));
        assert!(matches!(parse_origin("http://x:99999"), Err(OriginError::Port(_))));
        for bad in [
            "localhost:3000",
            "http://",
            "http://x/path",
            "http://a b",
            "http://::1",
            "*",
        ] {
            assert!(parse_origin(bad).is_err(), "{bad}");
        }
    }
}

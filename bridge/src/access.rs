//! Who may connect to the stream, and what they may do.
//!
//! On a loopback address (the default, `127.0.0.1`) the bridge is open: the
//! person at the machine is its operator. Listening anywhere else
//! (`--listen 0.0.0.0:8080`) requires a token on the WebSocket URL
//! (`/ws?token=…`, which the app passes on from its own URL): the operator
//! token may start and stop recordings, the viewer token only watches. Both
//! are random 128-bit values printed at start, as part of the URLs to open.
//!
//! ## Threat model
//!
//! Other web sites the user visits run script in the user's browser, which
//! can reach the loopback bridge. Two checks keep them out:
//!
//! - **Host** (DNS rebinding): a page of `attacker.example` whose name the
//!   attacker re-points at 127.0.0.1 sends `Host: attacker.example:PORT`.
//!   An open (loopback) bridge answers only requests whose `Host` is a
//!   loopback name or address (`localhost`, `127.0.0.0/8`, `::1`, and those
//!   mapped into IPv6) with the bridge's own port — HTTP and WebSocket
//!   alike, 403 otherwise (as Jupyter and the Docker API do). A bridge
//!   beyond loopback needs its tokens, which no other site has.
//! - **Origin**: browsers send an `Origin` with every WebSocket handshake;
//!   it must be the bridge's own (its host the request's `Host`) or one of
//!   the origins allowed with `--allow-origin`. Clients that send none —
//!   command-line tools — are not browsers and pass.
//!
//! Loopback is decided by the address, IPv4-mapped IPv6 addresses included.

use std::fmt::Write as _;

use rand::TryRngCore as _;

/// What a connected client may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Start and stop recordings, and watch.
    Operator,
    /// Watch only.
    Viewer,
}

/// Why a connection was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Denied {
    /// No token where one is required.
    #[error(
        "this bridge requires a token: connect to /ws?token=… (printed when the bridge started)"
    )]
    NoToken,
    /// A token that is neither the operator's nor the viewer's.
    #[error("wrong token")]
    WrongToken,
    /// A request whose `Host` does not name this loopback bridge.
    #[error(
        "Host {0:?} refused: this loopback bridge answers only requests to localhost or a loopback address with its own port"
    )]
    ForeignHost(String),
    /// A browser page from another origin.
    #[error("cross-origin WebSocket from {origin} refused (the bridge serves {host})")]
    CrossOrigin {
        /// The page's origin.
        origin: String,
        /// The host the request was sent to.
        host: String,
    },
}

/// The tokens a bridge accepts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Access {
    tokens: Option<Tokens>,
    /// Origins besides the bridge's own whose pages may connect
    /// (`scheme://host[:port]`, compared without case).
    allowed_origins: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct Tokens {
    operator: String,
    viewer: String,
}

impl Access {
    /// No tokens: every client is an operator (loopback only).
    #[must_use]
    pub fn open() -> Self {
        Self {
            tokens: None,
            allowed_origins: Vec::new(),
        }
    }

    /// These two tokens.
    #[must_use]
    pub fn with_tokens(operator: String, viewer: String) -> Self {
        Self {
            tokens: Some(Tokens { operator, viewer }),
            allowed_origins: Vec::new(),
        }
    }

    /// Two fresh random tokens (128 bits each, from the operating system).
    ///
    /// # Errors
    /// The operating system's random source failed.
    pub fn generated() -> Result<Self, rand::rand_core::OsError> {
        Ok(Self::with_tokens(random_token()?, random_token()?))
    }

    /// The access a bridge listening on `address` needs: open on loopback,
    /// fresh tokens anywhere else.
    ///
    /// # Errors
    /// As [`Self::generated`].
    pub fn for_address(address: &std::net::SocketAddr) -> Result<Self, rand::rand_core::OsError> {
        if is_loopback(address.ip()) {
            Ok(Self::open())
        } else {
            Self::generated()
        }
    }

    /// The operator's and the viewer's token, when tokens are required.
    #[must_use]
    pub fn tokens(&self) -> Option<(&str, &str)> {
        self.tokens
            .as_ref()
            .map(|t| (t.operator.as_str(), t.viewer.as_str()))
    }

    /// The role `token` gives.
    ///
    /// # Errors
    /// No token or a wrong one where tokens are required.
    pub fn role_of(&self, token: Option<&str>) -> Result<Role, Denied> {
        let Some(tokens) = &self.tokens else {
            return Ok(Role::Operator);
        };
        let token = token.ok_or(Denied::NoToken)?;
        if constant_time_eq(token, &tokens.operator) {
            Ok(Role::Operator)
        } else if constant_time_eq(token, &tokens.viewer) {
            Ok(Role::Viewer)
        } else {
            Err(Denied::WrongToken)
        }
    }
}

impl Access {
    /// These access rules, pages of `origins` allowed to connect too.
    #[must_use]
    pub fn allowing_origins(mut self, origins: Vec<String>) -> Self {
        self.allowed_origins = origins;
        self
    }

    /// Checks a request's `Host` (see the module documentation): on an open
    /// bridge it must name a loopback host at `port`.
    ///
    /// # Errors
    /// A foreign or missing `Host` on an open bridge.
    pub fn check_host(&self, host: Option<&str>, port: u16) -> Result<(), Denied> {
        if self.tokens.is_some() {
            return Ok(());
        }
        match host {
            Some(host) if is_loopback_host(host, port) => Ok(()),
            other => Err(Denied::ForeignHost(other.unwrap_or("").to_owned())),
        }
    }

    /// Checks a handshake's `Origin` against its `Host` and the allowed
    /// origins (see the module documentation).
    ///
    /// # Errors
    /// A browser page from another origin.
    pub fn check_origin(&self, origin: Option<&str>, host: Option<&str>) -> Result<(), Denied> {
        let Some(origin) = origin else {
            return Ok(());
        };
        if self
            .allowed_origins
            .iter()
            .any(|allowed| allowed.trim_end_matches('/').eq_ignore_ascii_case(origin))
        {
            return Ok(());
        }
        // "scheme://host[:port]"; "null" from sandboxed pages never matches.
        let origin_host = origin.split_once("://").map(|(_, rest)| rest);
        match (origin_host, host) {
            (Some(origin_host), Some(host)) if origin_host.eq_ignore_ascii_case(host) => Ok(()),
            _ => Err(Denied::CrossOrigin {
                origin: origin.to_owned(),
                host: host.unwrap_or("?").to_owned(),
            }),
        }
    }
}

/// Whether `ip` is a loopback address, IPv4-mapped IPv6 ones included.
#[must_use]
pub fn is_loopback(ip: std::net::IpAddr) -> bool {
    match ip {
        std::net::IpAddr::V4(v4) => v4.is_loopback(),
        std::net::IpAddr::V6(v6) => {
            v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v4| v4.is_loopback())
        }
    }
}

/// Whether a `Host` header (`name[:port]`, `[v6]:port`) names a loopback
/// host at `port` (no port: 80).
fn is_loopback_host(host: &str, port: u16) -> bool {
    let host = host.trim();
    let (name, given_port) = if let Some(rest) = host.strip_prefix('[') {
        // [v6]:port
        let Some((address, after)) = rest.split_once(']') else {
            return false;
        };
        let port = match after.strip_prefix(':') {
            Some(p) => p.parse::<u16>().ok(),
            None if after.is_empty() => Some(80),
            None => None,
        };
        (address, port)
    } else {
        match host.rsplit_once(':') {
            Some((name, p)) => (name, p.parse::<u16>().ok()),
            None => (host, Some(80)),
        }
    };
    if given_port != Some(port) {
        return false;
    }
    name.eq_ignore_ascii_case("localhost")
        || name.parse::<std::net::IpAddr>().is_ok_and(is_loopback)
}

fn random_token() -> Result<String, rand::rand_core::OsError> {
    let mut bytes = [0_u8; 16];
    rand::rngs::OsRng.try_fill_bytes(&mut bytes)?;
    let mut text = String::with_capacity(32);
    for byte in bytes {
        let _ = write!(text, "{byte:02x}");
    }
    Ok(text)
}

/// Equality whose time does not depend on where the strings differ.
fn constant_time_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    a.len() == b.len() && a.iter().zip(b).fold(0_u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_is_open_and_other_addresses_need_a_token() {
        let local =
            Access::for_address(&"127.0.0.1:8080".parse().expect("address")).expect("access");
        assert_eq!(local.role_of(None), Ok(Role::Operator));
        let exposed =
            Access::for_address(&"0.0.0.0:8080".parse().expect("address")).expect("access");
        let (operator, viewer) = exposed.tokens().expect("tokens");
        assert_eq!(operator.len(), 32);
        assert_ne!(operator, viewer);
        assert_eq!(exposed.role_of(Some(operator)), Ok(Role::Operator));
        assert_eq!(exposed.role_of(Some(viewer)), Ok(Role::Viewer));
        assert_eq!(exposed.role_of(None), Err(Denied::NoToken));
        assert_eq!(exposed.role_of(Some("0123")), Err(Denied::WrongToken));
        let (a, b) = (
            Access::generated().expect("access"),
            Access::generated().expect("access"),
        );
        assert_ne!(a.tokens(), b.tokens(), "tokens are random");
    }

    #[test]
    fn cross_origin_pages_are_refused() {
        let access = Access::open();
        assert_eq!(access.check_origin(None, Some("host:8080")), Ok(()));
        assert_eq!(
            access.check_origin(Some("http://host:8080"), Some("host:8080")),
            Ok(())
        );
        assert!(matches!(
            access.check_origin(Some("https://evil.example"), Some("host:8080")),
            Err(Denied::CrossOrigin { .. })
        ));
        assert!(
            access
                .check_origin(Some("null"), Some("host:8080"))
                .is_err()
        );
        assert!(access.check_origin(Some("http://host:8080"), None).is_err());
        // An allowed origin passes.
        let allowing = Access::open().allowing_origins(vec!["https://lab.example".into()]);
        assert_eq!(
            allowing.check_origin(Some("https://LAB.example"), Some("127.0.0.1:8080")),
            Ok(())
        );
        assert!(
            allowing
                .check_origin(Some("https://other.example"), Some("127.0.0.1:8080"))
                .is_err()
        );
    }

    /// The DNS-rebinding reproducer: `Host` and `Origin` both naming the
    /// attacker's name at the bridge's port.
    #[test]
    fn a_loopback_bridge_answers_only_loopback_hosts() {
        let open = Access::open();
        for host in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST:8080",
            "[::1]:8080",
            "127.0.0.2:8080",
            "[::ffff:127.0.0.1]:8080",
        ] {
            assert_eq!(open.check_host(Some(host), 8080), Ok(()), "{host}");
        }
        for host in [
            "attacker.example:8080",
            "localhost:9090",
            "localhost",
            "127.0.0.1",
            "10.0.0.1:8080",
            "[::2]:8080",
            "[::1",
            "localhost.attacker.example:8080",
            "",
        ] {
            assert!(
                matches!(
                    open.check_host(Some(host), 8080),
                    Err(Denied::ForeignHost(_))
                ),
                "{host}"
            );
        }
        assert!(open.check_host(None, 8080).is_err());
        // With tokens the Host is not what protects the bridge.
        let tokens = Access::with_tokens("a".into(), "b".into());
        assert_eq!(tokens.check_host(Some("bridge.lab:8080"), 8080), Ok(()));
        // Loopback by address, IPv4-mapped too.
        for address in ["127.0.0.2:8080", "[::ffff:127.0.0.2]:8080", "[::1]:8080"] {
            let access = Access::for_address(&address.parse().expect("address")).expect("access");
            assert_eq!(access.tokens(), None, "{address}");
        }
        let mapped_public =
            Access::for_address(&"[::ffff:10.0.0.2]:8080".parse().expect("address"))
                .expect("access");
        assert!(mapped_public.tokens().is_some());
    }
}

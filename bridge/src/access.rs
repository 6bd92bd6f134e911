//! Who may connect to the stream, and what they may do.
//!
//! On a loopback address (the default, `127.0.0.1`) the bridge is open: the
//! person at the machine is its operator. Listening anywhere else
//! (`--listen 0.0.0.0:8080`) requires a token on the WebSocket URL
//! (`/ws?token=…`, which the app passes on from its own URL): the operator
//! token may start and stop recordings, the viewer token only watches. Both
//! are random 128-bit values printed at start, as part of the URLs to open.
//!
//! Browsers send an `Origin` header with every WebSocket handshake; a page
//! from another site must not reach a bridge through the visitor's browser,
//! so an `Origin` whose host differs from the `Host` the request was sent to
//! is refused (clients that send none — command-line tools — are not
//! browsers and pass).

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
        Self { tokens: None }
    }

    /// These two tokens.
    #[must_use]
    pub fn with_tokens(operator: String, viewer: String) -> Self {
        Self {
            tokens: Some(Tokens { operator, viewer }),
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
        if address.ip().is_loopback() {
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

/// Checks a handshake's `Origin` against its `Host` (see the module
/// documentation).
///
/// # Errors
/// A browser page from another host.
pub fn check_origin(origin: Option<&str>, host: Option<&str>) -> Result<(), Denied> {
    let Some(origin) = origin else {
        return Ok(());
    };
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
        assert_eq!(check_origin(None, Some("host:8080")), Ok(()));
        assert_eq!(
            check_origin(Some("http://host:8080"), Some("host:8080")),
            Ok(())
        );
        assert!(matches!(
            check_origin(Some("https://evil.example"), Some("host:8080")),
            Err(Denied::CrossOrigin { .. })
        ));
        assert!(check_origin(Some("null"), Some("host:8080")).is_err());
        assert!(check_origin(Some("http://host:8080"), None).is_err());
    }
}

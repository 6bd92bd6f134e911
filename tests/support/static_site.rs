//! A directory served as plain static files on a free loopback port — the
//! web app as any static host would serve it, with no bridge behind it.

use std::net::{Ipv4Addr, SocketAddr};
use std::path::Path;

use tower_http::services::ServeDir;

/// A static server; it stops when dropped.
pub struct StaticSite {
    /// Where it listens.
    pub local_addr: SocketAddr,
    task: tokio::task::JoinHandle<()>,
}

impl StaticSite {
    /// Serves `dir` (files only: no WebSocket, no bridge).
    pub async fn serve(dir: &Path) -> anyhow::Result<Self> {
        let listener =
            tokio::net::TcpListener::bind(SocketAddr::from((Ipv4Addr::LOCALHOST, 0))).await?;
        let local_addr = listener.local_addr()?;
        let app = axum::Router::new().fallback_service(ServeDir::new(dir));
        let task = tokio::spawn(async move {
            let _ = axum::serve(listener, app).await;
        });
        Ok(Self { local_addr, task })
    }
}

impl Drop for StaticSite {
    fn drop(&mut self) {
        self.task.abort();
    }
}

//! `chromedriver` and a headless Debian Chromium, driven over WebDriver.

use std::net::{Ipv4Addr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use fantoccini::{Client, ClientBuilder};
use serde_json::json;

/// How Chromium draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Graphics {
    /// WebGPU on SwiftShader's Vulkan (with the ANGLE flag of every run, the
    /// four flags that make a WebGPU canvas draw headless).
    WebGpu,
    /// No WebGPU: WebGL2 through ANGLE on SwiftShader.
    WebGl2,
}

/// Flags every headless run needs on these machines (root, closed network),
/// and ANGLE on SwiftShader named outright: left to fall back to software GL
/// by itself, Chromium composites the camera canvases so slowly that the page
/// receives about 6 of 25 frame sets per second (measured); named, it keeps up.
const BASE_ARGS: [&str; 9] = [
    "--headless=new",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1280,1000",
    "--use-angle=swiftshader",
];
const WEBGPU_ARGS: [&str; 3] = [
    "--enable-unsafe-webgpu",
    "--enable-features=Vulkan",
    "--use-vulkan=swiftshader",
];

fn executable(env_var: &str, default: &str) -> PathBuf {
    std::env::var_os(env_var).map_or_else(|| PathBuf::from(default), PathBuf::from)
}

/// A running chromedriver; killed when dropped.
pub struct ChromeDriver {
    child: Child,
    port: u16,
}

impl ChromeDriver {
    /// Starts chromedriver (`CHROMEDRIVER` overrides `/usr/bin/chromedriver`)
    /// on a free port and waits until it accepts connections.
    pub fn start() -> anyhow::Result<Self> {
        let path = executable("CHROMEDRIVER", "/usr/bin/chromedriver");
        let port = TcpListener::bind((Ipv4Addr::LOCALHOST, 0))?
            .local_addr()?
            .port();
        let child = Command::new(&path)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| {
                format!(
                    "cannot start {} (install it: apt-get install -y chromium chromium-driver)",
                    path.display()
                )
            })?;
        let driver = Self { child, port };
        let deadline = Instant::now() + Duration::from_secs(20);
        while TcpStream::connect((Ipv4Addr::LOCALHOST, port)).is_err() {
            if Instant::now() > deadline {
                bail!("chromedriver did not listen on port {port} within 20 s");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(driver)
    }

    /// Opens a browser session.
    pub async fn session(&self, graphics: Graphics) -> anyhow::Result<Client> {
        let profile = std::env::temp_dir().join(format!(
            "bodycap-chrome-{}-{}",
            std::process::id(),
            self.port
        ));
        let mut args: Vec<String> = BASE_ARGS.iter().map(|&arg| arg.to_owned()).collect();
        args.push(format!("--user-data-dir={}", profile.display()));
        if graphics == Graphics::WebGpu {
            args.extend(WEBGPU_ARGS.iter().map(|&arg| arg.to_owned()));
        }
        let binary = executable("CHROMIUM", "/usr/bin/chromium");
        let mut capabilities = serde_json::Map::new();
        capabilities.insert(
            "goog:chromeOptions".into(),
            json!({ "binary": binary, "args": args }),
        );
        capabilities.insert("goog:loggingPrefs".into(), json!({ "browser": "ALL" }));
        let connector = hyper_util::client::legacy::connect::HttpConnector::new();
        let client = ClientBuilder::new(connector)
            .capabilities(capabilities)
            .connect(&format!("http://127.0.0.1:{}", self.port))
            .await
            .context("cannot open a Chromium session through chromedriver")?;
        Ok(client)
    }
}

impl Drop for ChromeDriver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// chromedriver's (non-W3C, still served) command that returns and clears the
/// browser console log.
#[derive(Debug)]
struct GetBrowserLog;

impl fantoccini::wd::WebDriverCompatibleCommand for GetBrowserLog {
    fn endpoint(
        &self,
        base_url: &url::Url,
        session_id: Option<&str>,
    ) -> Result<url::Url, url::ParseError> {
        base_url.join(&format!(
            "session/{}/se/log",
            session_id.unwrap_or_default()
        ))
    }

    fn method_and_body(&self, _request_url: &url::Url) -> (http::Method, Option<String>) {
        (
            http::Method::POST,
            Some(json!({ "type": "browser" }).to_string()),
        )
    }
}

/// One console entry.
#[derive(Clone, Debug)]
pub struct ConsoleEntry {
    /// `SEVERE`, `WARNING`, `INFO`, …
    pub level: String,
    /// The text.
    pub message: String,
}

/// Everything the page logged since the last call: chromedriver's browser log
/// (which includes the browser's own errors, such as failed loads) and the
/// errors the page itself recorded in `window.__bodycapErrors`.
pub async fn console(client: &Client) -> anyhow::Result<Vec<ConsoleEntry>> {
    let mut entries = Vec::new();
    let log = client
        .issue_cmd(GetBrowserLog)
        .await
        .context("cannot read the console log")?;
    for entry in log.as_array().into_iter().flatten() {
        entries.push(ConsoleEntry {
            level: entry["level"].as_str().unwrap_or("?").to_owned(),
            message: entry["message"].as_str().unwrap_or_default().to_owned(),
        });
    }
    let recorded = client
        .execute("return window.__bodycapErrors || [];", vec![])
        .await
        .context("cannot read window.__bodycapErrors")?;
    for message in recorded.as_array().into_iter().flatten() {
        entries.push(ConsoleEntry {
            level: "SEVERE".into(),
            message: message
                .as_str()
                .map_or_else(|| message.to_string(), str::to_owned),
        });
    }
    Ok(entries)
}

/// The errors among `entries`.
#[must_use]
pub fn errors(entries: &[ConsoleEntry]) -> Vec<&ConsoleEntry> {
    entries
        .iter()
        .filter(|entry| entry.level == "SEVERE")
        .collect()
}

/// Reads an attribute of the element with `id`, `None` when absent.
pub async fn attribute(client: &Client, id: &str, name: &str) -> anyhow::Result<Option<String>> {
    let element = client.find(fantoccini::Locator::Id(id)).await?;
    Ok(element.attr(name).await?)
}

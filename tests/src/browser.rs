//! A real browser for the replay page's tests: headless Chromium loads a page, and the page's
//! probe (`#probe=t1,t2,...`, `#bench=N` in its URL) writes what it drew into the DOM, which
//! Chromium dumps; screenshots the same way.
//!
//! When to use: [`Browser::find`] once per test (it fails, naming the package to install, when
//! Chromium is missing: a browser test never passes without a browser), then
//! [`Browser::probe`] or [`Browser::screenshot`]. Each run gets its own fresh profile directory
//! and a watchdog.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Environment variable naming the Chromium executable (default: `chromium` on the PATH).
pub const CHROMIUM_ENV: &str = "KINOFLEET_CHROMIUM";

/// Longest a page may take to load and probe.
const WATCHDOG: Duration = Duration::from_secs(120);

/// Flags for a headless run on a machine with a closed network (no background connections,
/// no first-run work, no sandbox as root).
const HEADLESS: [&str; 10] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--virtual-time-budget=5000",
];

/// Why a browser run failed.
#[derive(Debug, thiserror::Error)]
pub enum BrowserError {
    /// No Chromium executable.
    #[error(
        "Chromium not found ({0}): install the Debian package `chromium` (.ci/run does), or set {CHROMIUM_ENV}"
    )]
    NotFound(String),
    /// It could not be started.
    #[error("cannot start {exe}: {error}")]
    Spawn {
        /// The executable.
        exe: String,
        /// The OS error.
        error: std::io::Error,
    },
    /// It ran past the watchdog and was killed.
    #[error("chromium ran longer than {0:?} and was killed")]
    Timeout(Duration),
    /// It exited unsuccessfully.
    #[error("chromium failed ({status}): {stderr}")]
    Failed {
        /// Exit status.
        status: String,
        /// The tail of its stderr.
        stderr: String,
    },
    /// The page wrote no probe result (its script did not run to the end).
    #[error("the page wrote no probe result; DOM tail: {0}")]
    NoProbe(String),
    /// The probe result is not JSON.
    #[error("the probe result is not JSON: {0}")]
    BadProbe(String),
}

/// A Chromium executable.
#[derive(Debug, Clone)]
pub struct Browser {
    exe: PathBuf,
}

impl Browser {
    /// Chromium from [`CHROMIUM_ENV`], or `chromium` / `chromium-browser` on the PATH.
    pub fn find() -> Result<Browser, BrowserError> {
        if let Some(exe) = std::env::var_os(CHROMIUM_ENV) {
            let exe = PathBuf::from(exe);
            return if exe.is_file() {
                Ok(Browser { exe })
            } else {
                Err(BrowserError::NotFound(format!(
                    "{CHROMIUM_ENV}={}",
                    exe.display()
                )))
            };
        }
        let path = std::env::var_os("PATH").unwrap_or_default();
        std::env::split_paths(&path)
            .flat_map(|dir| ["chromium", "chromium-browser"].map(|n| dir.join(n)))
            .find(|p| p.is_file())
            .map(|exe| Browser { exe })
            .ok_or_else(|| BrowserError::NotFound("not on the PATH".to_string()))
    }

    /// Loads `page` with `fragment` after its `#` and returns what its probe wrote.
    pub fn probe(&self, page: &Path, fragment: &str) -> Result<serde_json::Value, BrowserError> {
        let dom = self.run(&["--dump-dom".to_string(), url(page, fragment)])?;
        let marker = "<pre id=\"probe-result\" hidden=\"\">";
        let start = dom
            .find(marker)
            .map(|k| k + marker.len())
            .ok_or_else(|| BrowserError::NoProbe(tail(&dom)))?;
        let end = dom[start..]
            .find("</pre>")
            .map(|k| start + k)
            .ok_or_else(|| BrowserError::NoProbe(tail(&dom)))?;
        let text = unescape(&dom[start..end]);
        if text.is_empty() {
            return Err(BrowserError::NoProbe(tail(&dom)));
        }
        serde_json::from_str(&text).map_err(|e| BrowserError::BadProbe(format!("{e}: {text}")))
    }

    /// Loads `page` with `fragment` in a `width` x `height` window and saves a PNG to `out`.
    pub fn screenshot(
        &self,
        page: &Path,
        fragment: &str,
        out: &Path,
        (width, height): (u32, u32),
    ) -> Result<(), BrowserError> {
        self.run(&[
            format!("--window-size={width},{height}"),
            format!("--screenshot={}", out.display()),
            url(page, fragment),
        ])
        .map(|_| ())
    }

    /// Runs Chromium with the headless flags, a fresh profile and `args`; returns its stdout.
    fn run(&self, args: &[String]) -> Result<String, BrowserError> {
        let profile = fresh_profile_dir();
        let mut child = Command::new(&self.exe)
            .args(HEADLESS)
            .arg(format!("--user-data-dir={}", profile.display()))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|error| BrowserError::Spawn {
                exe: self.exe.display().to_string(),
                error,
            })?;
        // Read both pipes while it runs, so a chatty browser never blocks on a full pipe.
        let stdout = child.stdout.take().map(drain);
        let stderr = child.stderr.take().map(drain);
        let deadline = Instant::now() + WATCHDOG;
        let status = loop {
            match child.try_wait() {
                Ok(Some(status)) => break status,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(50))
                }
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    let _ = std::fs::remove_dir_all(&profile);
                    return Err(BrowserError::Timeout(WATCHDOG));
                }
            }
        };
        let _ = std::fs::remove_dir_all(&profile);
        let stdout = stdout.and_then(|h| h.join().ok()).unwrap_or_default();
        let stderr = stderr.and_then(|h| h.join().ok()).unwrap_or_default();
        if !status.success() {
            return Err(BrowserError::Failed {
                status: status.to_string(),
                stderr: tail(&stderr),
            });
        }
        Ok(stdout)
    }
}

fn drain(mut pipe: impl std::io::Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut text = String::new();
        let _ = pipe.read_to_string(&mut text);
        text
    })
}

fn fresh_profile_dir() -> PathBuf {
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    std::env::temp_dir().join(format!("kinofleet-chromium-{}-{n}", std::process::id()))
}

fn url(page: &Path, fragment: &str) -> String {
    let absolute = std::fs::canonicalize(page).unwrap_or_else(|_| page.to_path_buf());
    format!("file://{}#{fragment}", absolute.display())
}

/// The text of an HTML text node as serialised in a DOM dump.
fn unescape(text: &str) -> String {
    text.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&nbsp;", "\u{a0}")
        .replace("&amp;", "&")
}

fn tail(text: &str) -> String {
    let start = text.len().saturating_sub(600);
    let start = (start..text.len())
        .find(|&k| text.is_char_boundary(k))
        .unwrap_or(text.len());
    text[start..].to_string()
}

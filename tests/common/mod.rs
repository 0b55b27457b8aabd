//! Helpers shared by the integration tests.
// Each test binary includes this module and uses only part of it.
#![allow(dead_code)]
use std::path::Path;
use std::process::Command;

/// Opens the report in Debian's headless Chromium (`./test.sh` installs it):
/// the page logs no console message of its own, and every figure is laid
/// out at a visible size. A probe script, appended to a copy of the page,
/// lists the rendered figures and logs a marker, so the check cannot pass
/// with console logging broken.
pub fn report_renders_in_headless_chromium(rep: &Path, figures: &[&str]) {
    let chromium = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| Path::new(p).exists());
    let chromium =
        chromium.expect("headless Chromium is needed for the report test: run ./test.sh, which installs Debian's `chromium`, or `apt-get install chromium`");
    let html = std::fs::read_to_string(rep.join("report.html")).unwrap();
    let probe = r#"<script>
const shown = [...document.querySelectorAll("figure")].filter(f => {
  const s = f.querySelector("svg"); if (!s) return false;
  const r = s.getBoundingClientRect(); return r.width > 100 && r.height > 100;
}).map(f => f.id);
document.body.setAttribute("data-rendered", shown.join(" "));
console.log("xfer-probe-done");
</script></body>"#;
    std::fs::write(rep.join("probe.html"), html.replacen("</body>", probe, 1)).unwrap();
    let profile = tempfile::tempdir().unwrap();
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!(
            "file://{}",
            rep.join("probe.html").canonicalize().unwrap().display()
        ))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (dom, log) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(
        console.iter().any(|l| l.contains("xfer-probe-done")),
        "the probe never ran:\n{log}"
    );
    let errors: Vec<&&str> = console
        .iter()
        .filter(|l| !l.contains("xfer-probe-done"))
        .collect();
    assert!(
        errors.is_empty(),
        "the report logged to the console: {errors:#?}"
    );
    let rendered = dom
        .split("data-rendered=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .unwrap_or_default()
        .to_owned();
    for f in figures {
        assert!(
            rendered.split(' ').any(|r| r == *f),
            "figure {f} is not rendered (rendered: {rendered})"
        );
    }
}

/// Everything a spawned process prints, stdout and stderr together, collected
/// as it comes, so that a test can wait for a line (an event) instead of a time.
pub struct Said {
    text: std::sync::Arc<std::sync::Mutex<String>>,
    readers: Vec<std::thread::JoinHandle<()>>,
}

impl Said {
    /// Takes the child's piped stdout and stderr.
    pub fn collect(child: &mut std::process::Child) -> Said {
        use std::io::BufRead;
        let text = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let pipes: [Box<dyn std::io::Read + Send>; 2] = [
            Box::new(child.stdout.take().expect("piped stdout")),
            Box::new(child.stderr.take().expect("piped stderr")),
        ];
        let readers = pipes
            .into_iter()
            .map(|pipe| {
                let text = text.clone();
                std::thread::spawn(move || {
                    for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
                        let mut s = text.lock().unwrap();
                        s.push_str(&line);
                        s.push('\n');
                    }
                })
            })
            .collect();
        Said { text, readers }
    }

    pub fn has(&self, needle: &str) -> bool {
        self.text.lock().unwrap().contains(needle)
    }

    pub fn text(&self) -> String {
        self.text.lock().unwrap().clone()
    }

    /// Waits until `needle` has been printed; fails after `limit`, showing what was.
    pub fn wait_for(&self, needle: &str, limit: std::time::Duration) {
        let start = std::time::Instant::now();
        while !self.has(needle) {
            assert!(
                start.elapsed() < limit,
                "no `{needle}` within {limit:?} in:\n{}",
                self.text()
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }

    /// Everything, once the child has exited and its pipes are closed.
    pub fn finish(self) -> String {
        let Said { text, readers } = self;
        readers.into_iter().for_each(|r| r.join().unwrap());
        let all = text.lock().unwrap().clone();
        all
    }
}

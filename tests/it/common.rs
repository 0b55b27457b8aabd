//! What the integration tests share: the built `xfer` run in a folder, its
//! store read back as CSV, a child's output waited on line by line, and a
//! report opened in headless Chromium, and libtorch held to one thread.
use std::path::Path;
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

/// The repository: specs, recordings and scripts the tests use as shipped.
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs this test's libtorch on one thread, as the product's `threads: 1`
/// default does. libtorch's own default is a thread per core whose idle
/// threads spin: on the suite's busy cores that turned a 20-second test into
/// 170 seconds.
pub fn one_torch_thread() {
    tch::set_num_threads(1);
}

/// The built binary, to run in `dir`. `DATABASE_URL` is removed so that no
/// store leaks in from the caller: every test names its `--db`.
pub fn xfer(dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_xfer"));
    c.current_dir(dir).env_remove("DATABASE_URL");
    c
}

/// `xfer ARGS` in `dir`, to the end: exit code (-1 for a signal), stdout, stderr.
pub fn call(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = xfer(dir).args(args).output().expect("run xfer");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `xfer run spec.yaml --db DB` in `dir`, to the end.
pub fn run_spec(dir: &Path, db: &str) -> Output {
    xfer(dir)
        .args(["run", "spec.yaml", "--db", db])
        .output()
        .expect("run xfer")
}

/// Asserts that a command succeeded, showing what it printed to stderr if
/// not; returns that text.
pub fn succeeded(out: &Output) -> String {
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{said}");
    said
}

/// `xfer sql Q --db DB --csv` in `dir`: the CSV; the test fails if the query does.
pub fn sql(dir: &Path, db: &str, q: &str) -> String {
    let (code, out, err) = call(dir, &["sql", q, "--db", db, "--csv"]);
    assert_eq!(code, 0, "{q}: {err}");
    out
}

/// SQLite's `PRAGMA integrity_check` of the database file `db`, read in this
/// process ("ok" when whole).
pub fn integrity(db: &Path) -> String {
    let store = xfer::store::Store::open_reader(&db.to_path_buf().into()).unwrap();
    let t = store.query("PRAGMA integrity_check").unwrap();
    t.rows
        .iter()
        .map(|r| r[0].clone().unwrap_or_default())
        .collect::<Vec<_>>()
        .join("\n")
}

/// The project's Python environment (`./test.sh` installs it).
pub fn python() -> std::path::PathBuf {
    let p = root().join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: run ./test.sh, which installs the environment",
        p.display()
    );
    p
}

/// Polls `cond` every 10 ms until it holds (true) or `limit` passes (false).
pub fn poll(cond: impl FnMut() -> bool, limit: Duration) -> bool {
    poll_every(Duration::from_millis(10), cond, limit)
}

/// `poll` at another interval: 1 ms to catch a moment, 100 ms for a costly check.
pub fn poll_every(every: Duration, mut cond: impl FnMut() -> bool, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return true;
        }
        std::thread::sleep(every);
    }
    cond()
}

/// The processes `pid` started, from /proc.
pub fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        if let Ok(s) = std::fs::read_to_string(task.path().join("children")) {
            out.extend(s.split_whitespace().filter_map(|p| p.parse::<u32>().ok()));
        }
    }
    out
}

/// The `xfer worker` processes whose command line mentions `needle` (a folder).
pub fn workers_in(needle: &str) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let cmd = String::from_utf8_lossy(&cmd);
            cmd.contains("\0worker\0") && cmd.contains(needle)
        })
        .collect()
}

/// Waits until `cond` holds; fails the test after `limit`.
pub fn wait_until(cond: impl FnMut() -> bool, limit: Duration) {
    assert!(poll(cond, limit), "timed out after {limit:?} waiting");
}

/// The text of every job journal (`events.jsonl`) under `dir`, at any depth.
pub fn journals(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p);
            } else if p.file_name().is_some_and(|n| n == "events.jsonl") {
                out.push(std::fs::read_to_string(&p).unwrap_or_default());
            }
        }
    }
    out
}

/// How many job journals under `dir` have a line with `needle` (an entry
/// kind, as `"curve"` for a learning-curve point).
pub fn journals_with(dir: &Path, needle: &str) -> usize {
    journals(dir).iter().filter(|j| j.contains(needle)).count()
}

/// SIGKILL, then reaps it.
pub fn kill9(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// Caps the child's address space at `bytes` (RLIMIT_AS), set between fork and exec.
pub fn limit_memory(c: &mut Command, bytes: u64) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        })
    }
}

/// Headless Chromium, as `./test.sh` installs it (Debian's `chromium`).
fn chromium() -> &'static str {
    ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| Path::new(p).exists())
        .expect("headless Chromium is needed for the report test: run ./test.sh, which installs Debian's `chromium`, or `apt-get install chromium`")
}

/// The screen a reviewer opens the report on.
pub const SCREEN: (u32, u32) = (1400, 900);

fn chromium_at(page: &Path, extra: &[String]) -> Output {
    let profile = tempfile::tempdir().unwrap();
    Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--window-size={},{}", SCREEN.0, SCREEN.1))
        .args(extra)
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("file://{}", page.canonicalize().unwrap().display()))
        .output()
        .unwrap()
}

/// Opens the report in headless Chromium at 1400 × 900, as a reviewer would:
/// the page logs no console message of its own; the findings' forest plot
/// and their sentences lie on the first screen; and every figure named is
/// drawn (an SVG laid out at a visible size, with shapes in it, and the
/// axis labels or task names it should have). A probe script, appended to a
/// copy of the page, measures the figures and logs a marker, so the check
/// cannot pass with console logging broken. The first screen is kept as
/// `target/tmp/report-screens/<name>.png`, the test's artifact.
pub fn report_renders_in_headless_chromium(rep: &Path, figures: &[&str]) {
    let html = std::fs::read_to_string(rep.join("report.html")).unwrap();
    let probe = r#"<script>
const seen = [...document.querySelectorAll("figure")].map(f => {
  const s = f.querySelector("svg"); if (!s) return f.id + ":nosvg";
  const r = s.getBoundingClientRect();
  const shapes = s.querySelectorAll("path,polyline,polygon,rect,circle,line").length;
  const texts = [...s.querySelectorAll("text")].map(t => t.textContent.trim()).filter(t => t).length;
  const ok = r.width > 100 && r.height > 100 && shapes > 3 && texts >= 3;
  return f.id + ":" + (ok ? "drawn" : "empty") + ":" + Math.round(r.top + scrollY) + ":" + Math.round(r.bottom + scrollY);
});
const v = document.getElementById("verdicts");
document.body.setAttribute("data-rendered", seen.join(" "));
document.body.setAttribute("data-screen", innerWidth + "x" + innerHeight + " verdicts:" + (v ? Math.round(v.getBoundingClientRect().bottom + scrollY) : -1));
console.log("xfer-probe-done");
</script></body>"#;
    std::fs::write(rep.join("probe.html"), html.replacen("</body>", probe, 1)).unwrap();
    let out = chromium_at(&rep.join("probe.html"), &["--dump-dom".into()]);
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
    let attr = |name: &str| {
        dom.split(&format!("{name}=\""))
            .nth(1)
            .and_then(|s| s.split('"').next())
            .unwrap_or_default()
            .to_owned()
    };
    let (rendered, screen) = (attr("data-rendered"), attr("data-screen"));
    // The width sets the layout; what lies above 900 px from the top is the
    // first screen whatever height the headless window gives the page.
    assert!(
        screen.starts_with(&format!("{}x", SCREEN.0)),
        "the page was not laid out {} px wide: {screen}",
        SCREEN.0
    );
    // (id, drawn, top, bottom) of every figure on the page.
    let seen: Vec<(&str, bool, i64, i64)> = rendered
        .split(' ')
        .filter_map(|f| {
            let p: Vec<&str> = f.split(':').collect();
            Some((
                p[0],
                *p.get(1)? == "drawn",
                p.get(2)?.parse().ok()?,
                p.get(3)?.parse().ok()?,
            ))
        })
        .collect();
    let forest = seen.iter().find(|f| f.0 == "findings");
    assert!(
        forest.is_some_and(|f| f.1 && f.3 <= SCREEN.1 as i64),
        "the findings' forest plot must be drawn on the first {SCREEN:?} screen: {rendered}"
    );
    let verdicts_bottom: i64 = screen
        .rsplit("verdicts:")
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(-1);
    assert!(
        (0..=SCREEN.1 as i64).contains(&verdicts_bottom),
        "the findings' sentences must end on the first screen: {screen}"
    );
    for f in figures.iter().chain(["findings"].iter()) {
        assert!(
            seen.iter().any(|s| s.0 == *f && s.1),
            "figure {f} is not drawn (figures: {rendered})"
        );
        // Its axis labels or task names, as text in its SVG.
        let svg = std::fs::read_to_string(rep.join(format!("{f}.svg"))).unwrap();
        let labels: &[&str] = match *f {
            "findings" => &["difference"],
            "direct_copy" => &["trained on (source)", "evaluated on (target)"],
            "transfer_bars" => &["task", "greedy success rate"],
            _ => &["training iterations", "greedy success rate"],
        };
        for l in labels {
            assert!(svg.contains(l), "figure {f} has no axis label `{l}`");
        }
    }
    // The first screen, kept for a reader of the test run.
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-screens");
    std::fs::create_dir_all(&shots).unwrap();
    // Named after the test (libtest names its thread after it).
    let name = std::thread::current()
        .name()
        .map_or("report".into(), |n| n.replace("::", "-"));
    let shot = shots.join(format!("{name}.png"));
    let out = chromium_at(
        &rep.join("report.html"),
        &[format!("--screenshot={}", shot.display())],
    );
    assert!(
        out.status.success() && std::fs::metadata(&shot).is_ok_and(|m| m.len() > 10_000),
        "no screenshot at {}: {}",
        shot.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("the report's first screen: {}", shot.display());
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

//! Walking the job DAG: the plan's petgraph graph, restricted to the jobs
//! that run, with each edge saying which checkpoint of the upstream run the
//! downstream job needs. A job is ready when all its in-edges are satisfied
//! (counted, not rescanned): an edge is satisfied when the upstream's journal
//! shows that checkpoint (or names it as the final one when it finishes).
//! So a fine-tune starts as soon as the 10k checkpoint of its source run
//! exists. A job whose checkpoint the upstream finished without writing is
//! failed at once with why, never started on a file that is not there.
//!
//! Among ready jobs the one with the longest expected chain of work ahead of
//! it (its own cost plus the costliest path of jobs that wait on it) goes
//! first: the critical-path rule of list scheduling, which starts the long
//! runs that others wait for early and leaves short evaluations to fill the
//! gaps at the end.
//!
//! Ready jobs go to a rayon pool of N threads, each driving one job at a
//! time on the `xfer worker --serve` process of its slot, which runs the
//! slot's jobs one after another (a short job would otherwise spend most of
//! its time starting libtorch and CPython). A job that does not succeed ends
//! its process, and the slot's next job starts a fresh one. The calling
//! thread receives every `JobEvent` (it alone writes anything). A failed
//! job blocks only what waits on it. The first SIGINT or SIGTERM stops new
//! work and asks workers to checkpoint; a second one kills them.
//!
//! A job that makes no progress for its limit (see `stall`) is killed by its
//! backend and reported as stalled; the walk runs it again at once, from
//! its last checkpoint and journal offset, at most its `stall.retries` times,
//! and then counts it as failed.
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use petgraph::graph::{DiGraph, EdgeIndex, NodeIndex};
use petgraph::visit::EdgeRef;
use petgraph::Direction;

use super::event::{Exit, JobEvent};
use super::journal::{self, Entry};
use super::protocol::{WorkerJob, WorkerMessage, EXIT_INTERRUPTED, JOB_END, JOB_FILE};
use super::stall::{self, StallRule, Watch};
use crate::plan::graph::Needs;
use crate::plan::JobId;

/// One job to run.
#[derive(Clone, Debug)]
pub struct WorkItem {
    pub id: JobId,
    /// Shown in progress lines, e.g. "finetune[source=right,target=left] seed 0".
    pub label: String,
    pub job: WorkerJob,
    /// The job's folder: its job file, journal and checkpoints.
    pub dir: PathBuf,
    /// Journal bytes the store has already ingested.
    pub offset: u64,
    /// Expected seconds of work left (see `plan::cost`).
    pub cost: f64,
    /// When the job counts as stalled, and how often it is then retried.
    pub stall: StallRule,
}

/// The jobs to run and what each needs of the others.
pub type JobGraph = DiGraph<WorkItem, Needs>;

/// How a batch ended.
#[derive(Debug, Default)]
pub struct WalkResult {
    pub done: Vec<JobId>,
    pub failed: Vec<(JobId, String)>,
    /// Jobs not run because something they need failed or the run was interrupted.
    pub blocked: Vec<JobId>,
    pub interrupted: bool,
    /// Jobs left running on the cluster when the orchestrator detached.
    pub detached: Vec<JobId>,
    /// The first failure that said a filesystem is full (`event::disk_full`)
    /// or a folder cannot be written (`event::unwritable`): no job was
    /// started after it.
    pub disk_full: Option<(JobId, String)>,
}

/// What the scheduler's channel carries.
pub enum Msg {
    Event(JobEvent),
    Signal,
}

/// The worker executable: this program, with the `worker` subcommand.
pub fn worker_exe() -> PathBuf {
    std::env::current_exe().unwrap_or_else(|_| PathBuf::from("xfer"))
}

/// Writes the job file atomically (temporary file, sync, rename).
pub fn write_job_file(dir: &Path, job: &WorkerJob) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let path = dir.join(JOB_FILE);
    let tmp = dir.join(format!("{JOB_FILE}.tmp"));
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(
        serde_json::to_string_pretty(job)
            .expect("job serialises")
            .as_bytes(),
    )?;
    f.sync_all()?;
    std::fs::rename(&tmp, &path)?;
    Ok(path)
}

/// What a worker's journal said of its attempt so far.
#[derive(Default)]
struct Said {
    finished: bool,
    /// The error of a `failed` entry: what went wrong, in the worker's words.
    failed: Option<String>,
}

/// Reads the rest of a job's journal into an event.
fn ingest(
    item: &WorkItem,
    offset: &mut u64,
    said: &mut Said,
    event: &impl Fn(JobEvent),
) -> Result<(), String> {
    let batch = journal::read(&item.dir, *offset).map_err(|e| e.to_string())?;
    if batch.to == *offset && batch.from == *offset {
        return Ok(());
    }
    for e in &batch.entries {
        match e {
            Entry::Finished { .. } => said.finished = true,
            Entry::Failed { error } => said.failed = Some(error.clone()),
            _ => {}
        }
    }
    *offset = batch.to;
    event(JobEvent::Journal {
        job: item.id.clone(),
        batch,
    });
    Ok(())
}

/// A wake-up this much later than asked for means this process itself was
/// not running (stopped by Ctrl-Z or SIGSTOP, or starved): nobody watched
/// the worker meanwhile, so its clock starts again rather than count that
/// time as its silence.
const LATE_WAKE: Duration = Duration::from_secs(1);

/// Kills a worker and everything it started (it leads its own process group).
fn kill_group(pid: u32) {
    // SAFETY: kill(2) on a child's process group; at worst it is gone. A
    // stopped process dies of SIGKILL too.
    unsafe {
        libc::kill(-(pid as i32), libc::SIGKILL);
    }
}

/// A slot's serving worker (`xfer worker --serve ROOT`) between jobs: its
/// stdin, and its stdout and stderr lines as they arrive.
struct Serving {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
    errs: Receiver<String>,
    root: PathBuf,
}

impl Serving {
    /// Starts `exe worker --serve root`.
    fn start(exe: &Path, root: &Path) -> std::io::Result<Serving> {
        let parent = std::process::id() as i32;
        let mut cmd = Command::new(exe);
        // Workers never touch the store; its URL (maybe with a password) stays here.
        cmd.env_remove("DATABASE_URL");
        cmd.arg("worker")
            .arg("--serve")
            .arg(root)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // Its own process group, so that a stalled worker is killed together
        // with anything it started (netconvert). Signals from the terminal reach
        // this process only, which forwards them (`Local::interrupt`).
        cmd.process_group(0);
        // SAFETY: runs in the child between fork and exec and calls only
        // async-signal-safe functions. The parent-death signal is set before the
        // worker loads anything (libtorch's and CPython's initialisers run at
        // exec), then the parent is checked again: if it died before prctl took
        // effect, the child would otherwise never get the signal. The signal is
        // tied to the thread that forked, a pool thread that lives as long as
        // `execute` (and so as long as the `Local` that keeps this process).
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0
                    || libc::getppid() != parent
                {
                    return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                }
                Ok(())
            });
        }
        let mut child = cmd.spawn()?;
        let stdin = child.stdin.take().expect("piped stdin");
        // Lines arrive through channels, so that silence can time out.
        let lines = line_channel(child.stdout.take().expect("piped stdout"));
        let errs = line_channel(child.stderr.take().expect("piped stderr"));
        Ok(Serving {
            child,
            stdin,
            lines,
            errs,
            root: root.to_owned(),
        })
    }

    /// Gives it the job `id` (a folder in its root). Whatever it printed
    /// while idle belongs to no job and is dropped.
    fn give(&mut self, id: &std::ffi::OsStr) -> std::io::Result<()> {
        use std::os::unix::ffi::OsStrExt;
        while self.errs.try_recv().is_ok() || self.lines.try_recv().is_ok() {}
        self.stdin.write_all(id.as_bytes())?;
        self.stdin.write_all(b"\n")?;
        self.stdin.flush()
    }

    /// Kills an idle one (nothing of a job is in flight) and reaps it.
    fn end(mut self) {
        kill_group(self.child.id());
        let _ = self.child.wait();
    }
}

/// A thread that sends each line of `pipe` until it closes (bytes that are
/// not UTF-8 replaced: the pipe is always drained, so the worker never
/// blocks on a full one).
fn line_channel(pipe: impl std::io::Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = channel::<String>();
    std::thread::spawn(move || {
        let mut pipe = BufReader::new(pipe);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match pipe.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
            if buf.last() == Some(&b'\n') {
                buf.pop();
            }
            if tx.send(String::from_utf8_lossy(&buf).into_owned()).is_err() {
                break;
            }
        }
    });
    rx
}

/// How long the end of a served job's stderr may lag its `Done` (it was
/// written before `Done`; this only bounds a worker that broke the protocol).
const STDERR_END_WAIT: Duration = Duration::from_secs(10);

/// What a worker printed on stderr: up to `JOB_END` (the job finished and
/// the process serves on), or all of it (the process has ended). The flag
/// says whether a served job's marker came; without it the process must not
/// serve again.
fn stderr_of(errs: &Receiver<String>, served: bool) -> (String, bool) {
    let mut out = String::new();
    loop {
        let line = if served {
            match errs.recv_timeout(STDERR_END_WAIT) {
                Ok(l) => l,
                Err(_) => return (out, false),
            }
        } else {
            match errs.recv() {
                Ok(l) => l,
                Err(_) => return (out, false),
            }
        };
        // The marker may end a line the job left unfinished.
        if served {
            if let Some(rest) = line.strip_suffix(JOB_END) {
                if !rest.is_empty() {
                    out.push_str(rest);
                    out.push('\n');
                }
                return (out, true);
            }
        }
        out.push_str(&line);
        out.push('\n');
    }
}

/// The slots' serving workers, each present between its jobs.
type Servers = Arc<Vec<Mutex<Option<Serving>>>>;

fn drive(
    item: WorkItem,
    worker: usize,
    exe: PathBuf,
    tx: Sender<Msg>,
    pids: Arc<Mutex<HashMap<JobId, u32>>>,
    servers: Servers,
) {
    let id = item.id.clone();
    let event = |e: JobEvent| {
        let _ = tx.send(Msg::Event(e));
    };
    event(JobEvent::Started {
        job: id.clone(),
        worker,
        label: item.label.clone(),
    });
    let start = Instant::now();
    let exited = |exit: Exit, stderr: String| {
        event(JobEvent::Exited {
            job: id.clone(),
            exit,
            seconds: start.elapsed().as_secs_f64(),
            stderr,
        })
    };
    if let Err(e) = write_job_file(&item.dir, &item.job) {
        return exited(
            Exit::Failed(format!(
                "cannot write the job file in {}: {e}",
                item.dir.display()
            )),
            String::new(),
        );
    }
    let (Some(root), Some(name)) = (item.dir.parent(), item.dir.file_name()) else {
        return exited(
            Exit::Failed(format!("{} is not a job folder", item.dir.display())),
            String::new(),
        );
    };
    let slot = servers.get(worker);
    let lock = |m: &'_ Mutex<Option<Serving>>| m.lock().unwrap_or_else(|p| p.into_inner()).take();
    // The slot's worker if it is alive and serves this root; otherwise (or if
    // it dies as it is given the job) a fresh one.
    let mut held = slot.and_then(lock);
    let mut given = None;
    for _ in 0..2 {
        let alive = held
            .as_mut()
            .is_some_and(|p| p.root == root && matches!(p.child.try_wait(), Ok(None)));
        let mut p = match held.take() {
            Some(p) if alive => p,
            other => {
                if let Some(p) = other {
                    p.end();
                }
                match Serving::start(&exe, root) {
                    Ok(p) => p,
                    Err(e) => {
                        return exited(
                            Exit::Failed(format!("cannot start {}: {e}", exe.display())),
                            String::new(),
                        )
                    }
                }
            }
        };
        match p.give(name) {
            Ok(()) => {
                given = Some(p);
                break;
            }
            Err(_) => p.end(),
        }
    }
    let Some(mut proc_) = given else {
        return exited(
            Exit::Failed(format!(
                "{} exits as soon as it is given a job",
                exe.display()
            )),
            String::new(),
        );
    };
    pids.lock()
        .unwrap_or_else(|p| p.into_inner())
        .insert(id.clone(), proc_.child.id());
    let (mut offset, mut said) = (item.offset, Said::default());
    let mut problem: Option<String> = None;
    let mut watch = Watch::start(item.stall.limit, Instant::now());
    let mut stalled: Option<Duration> = None;
    let mut served = false;
    let lines = &proc_.lines;
    loop {
        // Once killed, only the end of its output is awaited.
        let due = watch.last_progress + watch.limit;
        let next = if stalled.is_some() {
            lines.recv().map_err(|_| RecvTimeoutError::Disconnected)
        } else {
            lines.recv_timeout(watch.remaining(Instant::now()))
        };
        let line = match next {
            Ok(line) => line,
            Err(RecvTimeoutError::Disconnected) => break,
            Err(RecvTimeoutError::Timeout) => {
                let now = Instant::now();
                let late = now.saturating_duration_since(due);
                if late > LATE_WAKE {
                    watch.progress(now);
                } else if let Some(silent) = watch.stalled(now) {
                    kill_group(proc_.child.id());
                    stalled = Some(silent);
                }
                continue;
            }
        };
        watch.progress(Instant::now());
        match serde_json::from_str::<WorkerMessage>(&line) {
            Ok(WorkerMessage::Progress {
                iteration,
                total,
                recent_success,
            }) => event(JobEvent::Progress {
                job: id.clone(),
                iteration,
                total,
                recent_success,
            }),
            Ok(WorkerMessage::Journal { .. }) => {
                if let Err(e) = ingest(&item, &mut offset, &mut said, &event) {
                    problem.get_or_insert(e);
                }
            }
            // Once killed, only the end of its output counts.
            Ok(WorkerMessage::Done) if stalled.is_none() => {
                served = true;
                break;
            }
            Ok(WorkerMessage::Done) => {}
            Err(e) => {
                problem.get_or_insert(format!("unreadable worker message `{line}`: {e}"));
            }
        }
    }
    // The exit code (`None`: killed by a signal), 0 for a job served to its end.
    let status = if served {
        Ok(Some(0))
    } else {
        proc_.child.wait().map(|s| s.code())
    };
    pids.lock().unwrap_or_else(|p| p.into_inner()).remove(&id);
    // Whatever the worker journaled after its last message, or before it died.
    if let Err(e) = ingest(&item, &mut offset, &mut said, &event) {
        problem.get_or_insert(e);
    }
    let finished = said.finished;
    let (stderr, marked) = stderr_of(&proc_.errs, served);
    // A worker that served its job to the end waits for the slot's next one.
    match slot {
        Some(m) if served && marked && finished && problem.is_none() => {
            *m.lock().unwrap_or_else(|p| p.into_inner()) = Some(proc_);
        }
        _ if served => proc_.end(),
        _ => {}
    }
    let exit = match (status, problem, stalled) {
        // Killed for its silence, unless its journal says it had finished.
        (_, None, Some(_)) if finished => Exit::Done,
        (_, _, Some(silent)) => Exit::Stalled {
            silent_s: silent.as_secs_f64(),
            limit_s: watch.limit.as_secs_f64(),
            retried: false,
        },
        (_, Some(p), None) => Exit::Failed(p),
        (Ok(Some(0)), None, None) if finished => Exit::Done,
        (Ok(Some(0)), None, None) => {
            Exit::Failed("the worker exited without journaling that the job finished".into())
        }
        (Ok(Some(EXIT_INTERRUPTED)), None, None) => Exit::Interrupted,
        (Ok(code), None, None) => Exit::Failed(match (code, said.failed) {
            (Some(_), Some(error)) => error,
            // A worker that could not journal its error (its journal gone) said it here.
            (Some(c), None) => match last_message(&stderr) {
                Some(m) => format!("worker exited with code {c}: {m}"),
                None => format!("worker exited with code {c}"),
            },
            (None, _) => "worker was killed by a signal".to_owned(),
        }),
        (Err(e), None, None) => Exit::Failed(format!("cannot wait for the worker: {e}")),
    };
    exited(exit, stderr);
}

/// The last message on a worker's stderr: its last unindented line and the
/// indented ones after it (a hint, a cause).
fn last_message(stderr: &str) -> Option<String> {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    let start = lines.iter().rposition(|l| !l.starts_with(' '))?;
    Some(lines[start..].join("\n"))
}

fn signal_all(pids: &Mutex<HashMap<JobId, u32>>, sig: i32) {
    for pid in pids.lock().unwrap_or_else(|p| p.into_inner()).values() {
        if sig == libc::SIGKILL {
            kill_group(*pid);
            continue;
        }
        // SAFETY: kill(2) on a child's pid; at worst the process is gone.
        unsafe {
            libc::kill(*pid as i32, sig);
        }
    }
}

/// Each job's expected cost plus the costliest chain of jobs waiting on it.
fn critical_path(graph: &JobGraph) -> Vec<f64> {
    let order = petgraph::algo::toposort(graph, None).expect("the plan's graph is acyclic");
    let mut chain = vec![0.0; graph.node_count()];
    for &n in order.iter().rev() {
        let after = graph
            .neighbors_directed(n, Direction::Outgoing)
            .map(|m| chain[m.index()])
            .fold(0.0, f64::max);
        chain[n.index()] = graph[n].cost.max(0.0) + after;
    }
    chain
}

/// The walk's state: in-edges left per job, and the ready queue.
struct Walk {
    waiting_on: Vec<usize>,
    satisfied: Vec<bool>,
    ready: BinaryHeap<(u64, Reverse<JobId>, usize)>,
    chain: Vec<f64>,
}

impl Walk {
    fn new(graph: &JobGraph) -> Walk {
        let chain = critical_path(graph);
        let waiting_on: Vec<usize> = graph
            .node_indices()
            .map(|n| graph.edges_directed(n, Direction::Incoming).count())
            .collect();
        let mut w = Walk {
            waiting_on,
            satisfied: vec![false; graph.edge_count()],
            ready: BinaryHeap::new(),
            chain,
        };
        for n in graph.node_indices() {
            if w.waiting_on[n.index()] == 0 {
                w.push(graph, n);
            }
        }
        w
    }

    fn push(&mut self, graph: &JobGraph, n: NodeIndex) {
        // Milliseconds of expected chain: an integer key, ties broken by id.
        self.ready.push((
            (self.chain[n.index()] * 1000.0) as u64,
            Reverse(graph[n].id.clone()),
            n.index(),
        ));
    }

    /// The out-edges of `n` not satisfied yet: their targets and what they need.
    fn unmet(&self, graph: &JobGraph, n: NodeIndex) -> Vec<(NodeIndex, Needs)> {
        graph
            .edges_directed(n, Direction::Outgoing)
            .filter(|e| !self.satisfied[e.id().index()])
            .map(|e| (e.target(), *e.weight()))
            .collect()
    }

    /// Satisfies the out-edges of `n` that `holds` accepts.
    fn satisfy(&mut self, graph: &JobGraph, n: NodeIndex, holds: impl Fn(Needs) -> bool) {
        let edges: Vec<(EdgeIndex, NodeIndex, Needs)> = graph
            .edges_directed(n, Direction::Outgoing)
            .map(|e| (e.id(), e.target(), *e.weight()))
            .collect();
        for (e, to, needs) in edges {
            if !self.satisfied[e.index()] && holds(needs) {
                self.satisfied[e.index()] = true;
                self.waiting_on[to.index()] -= 1;
                if self.waiting_on[to.index()] == 0 {
                    self.push(graph, to);
                }
            }
        }
    }
}

/// Why a job fails that needs a checkpoint its upstream run finished
/// without writing (a worker on a job file from before the spec asked for
/// it: one that outlived its orchestrator, or a reattached cluster job).
fn never_written(upstream: &str, needs: Needs) -> String {
    format!(
        "needs the checkpoint at iteration {} of {upstream}, which finished without writing it\n  (hint: run `xfer run` again: it sees the checkpoint missing and makes it again from the newest checkpoint below it)",
        needs.iteration
    )
}

/// Where jobs run: worker processes on this machine, or cluster jobs. A
/// backend sends every `JobEvent` of the jobs it launched to the scheduler's
/// channel; the scheduler decides what runs when.
pub trait Backend {
    /// How many jobs may run at once.
    fn slots(&self) -> usize;
    /// Called once before the walk, with the channel events go to.
    fn begin(&mut self, _tx: &Sender<Msg>) {}
    /// Jobs already running when the walk starts (reattached cluster jobs).
    fn attached(&self) -> Vec<JobId> {
        Vec::new()
    }
    /// Starts a ready job on worker slot `slot`. `on_event` is the
    /// scheduler's consumer, called synchronously (for what must be stored
    /// before it can be lost, e.g. a cluster submission); `false` means it
    /// could not record the event, and the job must not start.
    fn launch(
        &mut self,
        item: WorkItem,
        slot: usize,
        tx: &Sender<Msg>,
        on_event: &mut dyn FnMut(&JobEvent) -> bool,
    );
    /// The `n`-th SIGINT or SIGTERM arrived. `true`: stop waiting now and
    /// leave running jobs alone (detach); `false`: wait for them to end.
    fn interrupt(&mut self, n: u32) -> bool;
}

/// Worker processes on this machine, one per slot, each driven by a thread
/// of a rayon pool and serving the slot's jobs one after another.
pub struct Local {
    pool: rayon::ThreadPool,
    workers: usize,
    exe: PathBuf,
    pids: Arc<Mutex<HashMap<JobId, u32>>>,
    servers: Servers,
}

/// The idle serving workers end with the walk, before the pool's threads
/// (their parent-death signal is tied to those).
impl Drop for Local {
    fn drop(&mut self) {
        for m in self.servers.iter() {
            if let Some(p) = m.lock().unwrap_or_else(|p| p.into_inner()).take() {
                p.end();
            }
        }
    }
}

impl Local {
    pub fn new(workers: usize, exe: &Path) -> Local {
        let workers = workers.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(workers)
            .build()
            .expect("thread pool");
        Local {
            pool,
            workers,
            exe: exe.to_owned(),
            pids: Arc::default(),
            servers: Arc::new((0..workers).map(|_| Mutex::new(None)).collect()),
        }
    }
}

impl Backend for Local {
    fn slots(&self) -> usize {
        self.workers
    }

    fn launch(
        &mut self,
        item: WorkItem,
        slot: usize,
        tx: &Sender<Msg>,
        _: &mut dyn FnMut(&JobEvent) -> bool,
    ) {
        let (tx, pids, exe) = (tx.clone(), Arc::clone(&self.pids), self.exe.clone());
        let servers = Arc::clone(&self.servers);
        self.pool
            .spawn(move || drive(item, slot, exe, tx, pids, servers));
    }

    /// The first asks every worker to checkpoint and exit; a second kills them.
    fn interrupt(&mut self, n: u32) -> bool {
        signal_all(
            &self.pids,
            if n == 1 { libc::SIGINT } else { libc::SIGKILL },
        );
        false
    }
}

/// Runs the jobs of `graph` on `workers` parallel worker processes of `exe`,
/// calling `on_event` on this thread for every event, in arrival order.
pub fn execute(
    graph: JobGraph,
    workers: usize,
    exe: &Path,
    on_event: impl FnMut(&JobEvent) -> bool,
) -> WalkResult {
    let mut local = Local::new(workers, exe);
    walk(graph, &mut local, on_event)
}

/// Walks `graph` on `backend`, calling `on_event` on this thread for every
/// event, in arrival order. When `on_event` returns `false` (it could not
/// record an event) nothing more is started, as after a first Ctrl-C.
pub fn walk(
    graph: JobGraph,
    backend: &mut dyn Backend,
    mut on_event: impl FnMut(&JobEvent) -> bool,
) -> WalkResult {
    let (tx, rx) = channel::<Msg>();
    // Ctrl-C and SIGTERM become messages on the same channel.
    let handle = signal_hook::iterator::Signals::new([
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
    ])
    .ok()
    .map(|mut sig| {
        let handle = sig.handle();
        let tx = tx.clone();
        std::thread::spawn(move || {
            for _ in sig.forever() {
                if tx.send(Msg::Signal).is_err() {
                    break;
                }
            }
        });
        handle
    });

    backend.begin(&tx);
    let index: HashMap<JobId, NodeIndex> = graph
        .node_indices()
        .map(|n| (graph[n].id.clone(), n))
        .collect();
    let mut walk = Walk::new(&graph);
    let mut started = vec![false; graph.node_count()];
    let mut free: Vec<usize> = (0..backend.slots().max(1)).rev().collect();
    let mut slot: HashMap<JobId, usize> = HashMap::new();
    for job in backend.attached() {
        if let Some(&n) = index.get(&job) {
            started[n.index()] = true;
            slot.insert(job, free.pop().unwrap_or(usize::MAX));
        }
    }
    walk.ready.retain(|(_, _, n)| !started[*n]);
    let mut outcome = WalkResult::default();
    let mut stopping = 0u32;
    // Per job: the journal bytes read so far (a retry goes on from there), and its stalls.
    let mut offsets: HashMap<JobId, u64> = HashMap::new();
    let mut stalls: HashMap<JobId, u32> = HashMap::new();
    loop {
        while stopping == 0 && !free.is_empty() {
            let Some((_, _, n)) = walk.ready.pop() else {
                break;
            };
            let n = NodeIndex::new(n);
            if started[n.index()] {
                continue; // reattached, or already running
            }
            let w = free.pop().expect("a free worker");
            started[n.index()] = true;
            slot.insert(graph[n].id.clone(), w);
            backend.launch(graph[n].clone(), w, &tx, &mut on_event);
        }
        if slot.is_empty() {
            break;
        }
        match rx.recv() {
            Ok(Msg::Event(mut e)) => {
                // A stalled job is retried while its budget lasts and the run goes on.
                if let JobEvent::Exited {
                    job,
                    exit: Exit::Stalled { retried, .. },
                    ..
                } = &mut e
                {
                    let n = stalls.entry(job.clone()).or_insert(0);
                    *n += 1;
                    let budget = index.get(job).map_or(0, |&i| graph[i].stall.retries);
                    *retried = stopping == 0 && *n <= budget;
                }
                if !on_event(&e) && stopping == 0 {
                    stopping = 1;
                    outcome.interrupted = true;
                    if backend.interrupt(1) {
                        outcome.detached = slot.keys().cloned().collect();
                        break;
                    }
                }
                match e {
                    JobEvent::Journal { job, batch } => {
                        offsets.insert(job.clone(), batch.to);
                        let Some(&n) = index.get(&job) else { continue };
                        for entry in &batch.entries {
                            match entry {
                                Entry::Checkpoint { iteration, .. } => {
                                    walk.satisfy(&graph, n, |needs| needs.iteration == *iteration)
                                }
                                Entry::Finished { checkpoint } => {
                                    let last = checkpoint.as_ref().map(|c| c.0);
                                    walk.satisfy(&graph, n, |needs| Some(needs.iteration) == last);
                                    // What it finished without writing can never come: those jobs fail now, saying why.
                                    for (to, needs) in walk.unmet(&graph, n) {
                                        if !started[to.index()] {
                                            started[to.index()] = true;
                                            outcome.failed.push((
                                                graph[to].id.clone(),
                                                never_written(&graph[n].label, needs),
                                            ));
                                        }
                                    }
                                }
                                _ => {}
                            }
                        }
                    }
                    JobEvent::Exited { job, exit, .. } => {
                        if let (Exit::Stalled { retried: true, .. }, 0, Some(&n)) =
                            (&exit, stopping, index.get(&job))
                        {
                            // Again, on the same slot, from where its journal was read to.
                            let mut item = graph[n].clone();
                            item.offset = offsets.get(&job).copied().unwrap_or(item.offset);
                            let w = slot.get(&job).copied().unwrap_or(usize::MAX);
                            backend.launch(item, w, &tx, &mut on_event);
                            continue;
                        }
                        if let Some(w) = slot.remove(&job) {
                            if w != usize::MAX {
                                free.push(w);
                            }
                        }
                        match exit {
                            Exit::Done => outcome.done.push(job),
                            Exit::Failed(error) => {
                                let wall = super::event::disk_full(&error)
                                    || super::event::unwritable(&error);
                                if wall && outcome.disk_full.is_none() {
                                    // Stop starting jobs; the running ones finish or fail on their own.
                                    stopping = stopping.max(1);
                                    outcome.disk_full = Some((job.clone(), error.clone()));
                                }
                                outcome.failed.push((job, error));
                            }
                            Exit::Interrupted => outcome.interrupted = true,
                            // Killed while the run was being stopped: as if interrupted.
                            Exit::Stalled { .. } if stopping > 0 => outcome.interrupted = true,
                            Exit::Stalled {
                                silent_s, limit_s, ..
                            } => {
                                let n = stalls.get(&job).copied().unwrap_or(1);
                                outcome
                                    .failed
                                    .push((job, stall::gave_up(silent_s, limit_s, n)));
                            }
                        }
                    }
                    _ => {}
                }
            }
            Ok(Msg::Signal) => {
                stopping += 1;
                outcome.interrupted = true;
                if backend.interrupt(stopping) {
                    outcome.detached = slot.keys().cloned().collect();
                    break;
                }
            }
            Err(_) => break,
        }
    }
    outcome.blocked = graph
        .node_indices()
        .filter(|n| !started[n.index()])
        .map(|n| graph[n].id.clone())
        .collect();
    if let Some(h) = handle {
        h.close();
    }
    outcome
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::config::DqnConfig;
    use crate::sim::{SimParams, SumoTask, Task};

    fn item(id: &str, cost: f64) -> WorkItem {
        WorkItem {
            id: JobId::new(id),
            label: id.into(),
            job: WorkerJob::Evaluate {
                checkpoint: PathBuf::new(),
                task: Task::Sumo(SumoTask::Right),
                sim: SimParams::default(),
                episodes: 1,
                seed: 0,
            },
            dir: PathBuf::new(),
            offset: 0,
            cost,
            stall: StallRule {
                limit: Duration::from_secs(3),
                retries: 2,
            },
        }
    }

    /// A backend whose every attempt journals 10 bytes and stalls, the first
    /// `stalls` times, then finishes.
    #[derive(Default)]
    struct Stalling {
        stalls: u32,
        /// Each launch: job, journal offset, slot.
        launches: Vec<(String, u64, usize)>,
    }

    impl Backend for Stalling {
        fn slots(&self) -> usize {
            1
        }

        fn launch(
            &mut self,
            item: WorkItem,
            slot: usize,
            tx: &Sender<Msg>,
            _: &mut dyn FnMut(&JobEvent) -> bool,
        ) {
            self.launches.push((item.id.to_string(), item.offset, slot));
            let job = item.id.clone();
            let batch = journal::Batch {
                from: item.offset,
                to: item.offset + 10,
                entries: Vec::new(),
            };
            let exit = if self.launches.len() as u32 <= self.stalls {
                Exit::Stalled {
                    silent_s: 3.2,
                    limit_s: 3.0,
                    retried: false,
                }
            } else {
                Exit::Done
            };
            for e in [
                JobEvent::Started {
                    job: job.clone(),
                    worker: slot,
                    label: item.label.clone(),
                },
                JobEvent::Journal {
                    job: job.clone(),
                    batch,
                },
                JobEvent::Exited {
                    job,
                    exit,
                    seconds: 1.0,
                    stderr: String::new(),
                },
            ] {
                tx.send(Msg::Event(e)).unwrap();
            }
        }

        fn interrupt(&mut self, _: u32) -> bool {
            false
        }
    }

    /// Walks one job on `backend`; returns the outcome and each exit the consumer saw.
    fn walk_one(backend: &mut Stalling) -> (WalkResult, Vec<Exit>) {
        let mut g = JobGraph::new();
        g.add_node(item("a", 1.0));
        let mut exits = Vec::new();
        let outcome = walk(g, backend, |e| {
            if let JobEvent::Exited { exit, .. } = e {
                exits.push(exit.clone());
            }
            true
        });
        (outcome, exits)
    }

    #[test]
    fn a_stalled_job_is_retried_at_once_from_where_its_journal_was_read() {
        let mut backend = Stalling {
            stalls: 1,
            ..Stalling::default()
        };
        let (outcome, exits) = walk_one(&mut backend);
        assert_eq!(
            exits,
            [
                Exit::Stalled {
                    silent_s: 3.2,
                    limit_s: 3.0,
                    retried: true
                },
                Exit::Done
            ]
        );
        assert_eq!(
            backend.launches,
            [("a".to_owned(), 0, 0), ("a".to_owned(), 10, 0)],
            "the retry goes on from byte 10, on the same slot"
        );
        assert_eq!(outcome.done, [JobId::new("a")]);
        assert!(outcome.failed.is_empty() && outcome.blocked.is_empty() && !outcome.interrupted);
    }

    #[test]
    fn a_job_that_stalls_past_its_retries_fails_with_what_to_do() {
        let mut backend = Stalling {
            stalls: 10,
            ..Stalling::default()
        };
        let (outcome, exits) = walk_one(&mut backend);
        let retried: Vec<bool> = exits
            .iter()
            .map(|e| matches!(e, Exit::Stalled { retried: true, .. }))
            .collect();
        assert_eq!(retried, [true, true, false], "2 retries, then given up");
        assert_eq!(
            backend.launches.iter().map(|l| l.1).collect::<Vec<_>>(),
            [0, 10, 20]
        );
        assert_eq!(
            exits[2].error().unwrap(),
            "no progress for 3 s (limit 3 s); killed; no retries left"
        );
        assert!(outcome.done.is_empty());
        let [(job, error)] = &outcome.failed[..] else {
            panic!("{:?}", outcome.failed)
        };
        assert_eq!(job, &JobId::new("a"));
        assert!(
            error.contains("it stalled 3 time(s) in this run") && error.contains("stall_timeout"),
            "{error}"
        );
    }

    /// A backend whose jobs journal the given entries, then finish.
    struct Journaling(HashMap<String, Vec<Entry>>, Vec<String>);

    impl Backend for Journaling {
        fn slots(&self) -> usize {
            1
        }

        fn launch(
            &mut self,
            item: WorkItem,
            slot: usize,
            tx: &Sender<Msg>,
            _: &mut dyn FnMut(&JobEvent) -> bool,
        ) {
            self.1.push(item.id.to_string());
            let job = item.id.clone();
            let entries = self.0.get(job.as_str()).cloned().unwrap_or_default();
            let batch = journal::Batch {
                from: 0,
                to: 1,
                entries,
            };
            for e in [
                JobEvent::Started {
                    job: job.clone(),
                    worker: slot,
                    label: item.label.clone(),
                },
                JobEvent::Journal {
                    job: job.clone(),
                    batch,
                },
                JobEvent::Exited {
                    job,
                    exit: Exit::Done,
                    seconds: 1.0,
                    stderr: String::new(),
                },
            ] {
                tx.send(Msg::Event(e)).unwrap();
            }
        }

        fn interrupt(&mut self, _: u32) -> bool {
            false
        }
    }

    #[test]
    fn a_job_whose_checkpoint_the_upstream_finished_without_is_failed_with_why_not_started() {
        let mut g = JobGraph::new();
        let run = g.add_node(item("run", 10.0));
        let early = g.add_node(item("early", 1.0));
        let late = g.add_node(item("late", 1.0));
        g.add_edge(run, early, Needs { iteration: 10 });
        g.add_edge(run, late, Needs { iteration: 40 });
        let ckpt = |iteration: u64| Entry::Checkpoint {
            iteration,
            path: PathBuf::new(),
            sha256: String::new(),
            numerics: None,
        };
        // A stale job file: checkpoints at 20 and 40, never at 10.
        let run_says = vec![
            ckpt(20),
            ckpt(40),
            Entry::Finished {
                checkpoint: Some((40, String::new())),
            },
        ];
        let mut backend = Journaling([("run".to_owned(), run_says)].into(), Vec::new());
        let outcome = walk(g, &mut backend, |_| true);
        assert_eq!(backend.1, ["run", "late"], "`early` is never started");
        assert_eq!(outcome.done, [JobId::new("run"), JobId::new("late")]);
        let [(job, error)] = &outcome.failed[..] else {
            panic!("{:?}", outcome.failed)
        };
        assert_eq!(job, &JobId::new("early"));
        assert!(
            error.starts_with(
                "needs the checkpoint at iteration 10 of run, which finished without writing it"
            ) && error.contains("run `xfer run` again"),
            "{error}"
        );
        assert!(outcome.blocked.is_empty());
        // The final checkpoint named by `finished` satisfies its edge even when not journaled again (a run that was complete).
        let mut g = JobGraph::new();
        let run = g.add_node(item("run", 10.0));
        let eval = g.add_node(item("eval", 1.0));
        g.add_edge(run, eval, Needs { iteration: 40 });
        let mut backend = Journaling(
            [(
                "run".to_owned(),
                vec![Entry::Finished {
                    checkpoint: Some((40, String::new())),
                }],
            )]
            .into(),
            Vec::new(),
        );
        let outcome = walk(g, &mut backend, |_| true);
        assert_eq!(
            (backend.1, outcome.failed.len()),
            (vec!["run".to_owned(), "eval".to_owned()], 0)
        );
    }

    fn pop(w: &mut Walk, g: &JobGraph) -> Vec<String> {
        std::iter::from_fn(|| w.ready.pop())
            .map(|(_, _, n)| g[NodeIndex::new(n)].id.to_string())
            .collect()
    }

    #[test]
    fn a_job_is_ready_once_the_checkpoint_it_needs_exists_and_long_chains_go_first() {
        let _ = DqnConfig::default();
        let mut g = JobGraph::new();
        let scratch = g.add_node(item("scratch", 100.0));
        let _short = g.add_node(item("short", 10.0));
        let finetune = g.add_node(item("finetune", 50.0));
        let eval = g.add_node(item("eval", 1.0));
        g.add_edge(scratch, finetune, Needs { iteration: 10 });
        g.add_edge(scratch, eval, Needs { iteration: 25 });
        let mut w = Walk::new(&g);
        assert_eq!(
            pop(&mut w, &g),
            ["scratch", "short"],
            "the run with 150 s of chain ahead goes before the 10 s one"
        );
        w.satisfy(&g, scratch, |n| n.iteration == 5);
        assert!(w.ready.is_empty());
        w.satisfy(&g, scratch, |n| n.iteration == 10);
        assert_eq!(
            pop(&mut w, &g),
            ["finetune"],
            "the fine-tune needs only the 10 checkpoint"
        );
        w.satisfy(&g, scratch, |_| true);
        assert_eq!(pop(&mut w, &g), ["eval"]);
        w.satisfy(&g, scratch, |_| true);
        assert!(w.ready.is_empty(), "an edge is satisfied once");
    }
}
